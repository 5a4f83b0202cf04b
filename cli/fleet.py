"""``auvlog catalog``, ``auvlog batch``, ``auvlog campaign`` and ``auvlog fleet``: the
mission catalogue and the work over it (library: :mod:`auvlog.fleet`)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any

import typer

from auvlog.fleet import DEFAULT_CATALOG
from auvlog_cli.common import echo_json, handle_errors
from auvlog_cli.helpfmt import Command, Group

catalog_app = typer.Typer(help="The mission catalogue (DuckDB): add logs, list, show.",
                          no_args_is_help=True, cls=Group)
batch_app = typer.Typer(help="Run ingest, replay, fit or report over catalogued missions on "
                        "Dask, one task per mission.", no_args_is_help=True, cls=Group)
fleet_app = typer.Typer(help="Across missions: thruster trends and change detection.",
                        no_args_is_help=True, cls=Group)

CatalogOpt = Annotated[Path, typer.Option("--catalog", help="Catalogue file (DuckDB); "
                                          "results go to <stem>.results/ beside it.")]
WhereOpt = Annotated[str | None, typer.Option(
    "--where", help="SQL expression over the missions view, e.g. \"vehicle = 'AUV-R' AND "
    "duration_s > 300\" (run in a sandbox: docs/fleet.md).")]
SchedulerOpt = Annotated[str | None, typer.Option(
    "--scheduler", help="Address of a running Dask scheduler (tcp://host:8786); its workers "
    "must see the same files. Default: a local cluster of --workers processes.")]
WorkersOpt = Annotated[int | None, typer.Option(
    "--workers", help="Processes of the local cluster (default 2).")]

LIST_COLUMNS = ("mission_id", "name", "version", "vehicle", "start_utc", "duration_s",
                "distance_m", "quality_problems", "ingest", "replay", "fit", "report")


@contextlib.contextmanager
def _count_bar(label: str, show: bool) -> Iterator[Callable[[int], bool]]:
    """``step(total)``: one more of ``total`` done on a stderr progress bar, made at the
    first step, only with ``show`` and a terminal (returns whether the bar is shown);
    closed on exit."""
    state: dict[str, Any] = {"bar": None}

    def step(total: int) -> bool:
        if not show or not sys.stderr.isatty():
            return False
        if state["bar"] is None:
            state["bar"] = typer.progressbar(length=total, label=label, file=sys.stderr)
            state["bar"].__enter__()
        state["bar"].update(1)
        return True

    try:
        yield step
    finally:
        if state["bar"] is not None:
            state["bar"].__exit__(None, None, None)


def _catalog(path: Path, create: bool = True) -> Any:
    """The :class:`auvlog.fleet.catalog.Catalog` at ``path``, imported only when a command
    runs (duckdb and pandas would add ~1 s to every ``--help``)."""
    from auvlog.fleet.catalog import Catalog

    return Catalog(path, create=create)


def _cell(v: Any) -> str:
    if v is None or v != v:  # None, NaN, NaT
        return "-"
    if isinstance(v, float):
        return f"{v:.1f}"
    return str(v)


def _json_cell(v: Any) -> Any:
    if v is None or v != v:
        return None
    return v.isoformat() if hasattr(v, "isoformat") else v


# ---------------------------------------------------------------------------- catalog
def catalog_add(
    paths: Annotated[list[str], typer.Argument(help="Log files, folders (searched "
                                               "recursively) or quoted globs.")],
    catalog: CatalogOpt = DEFAULT_CATALOG,
    map_: Annotated[Path | None, typer.Option("--map", help="One mapping for all these logs "
                                              "(default: <stem>.map.toml beside each).")] = None,
    vehicle: Annotated[Path | None, typer.Option(
        "--vehicle", help="Vehicle file of these missions (default: vehicle.toml in the log's "
        "folder, else the bundled AUV-R).")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Add logs (any format ingest reads) to the catalogue, keyed by content hash: adding a
    log again does nothing, a changed file becomes a new version."""
    with _catalog(catalog) as cat:
        res = cat.add(list(paths), mapping=map_, vehicle=vehicle)
    if as_json:
        echo_json({"added": res.added, "unchanged": res.unchanged})
        return
    for r in res.added:
        typer.echo(f"added {r['path']} ({r['format']}, version {r['version']}, "
                   f"{r['sha256'][:12]})")
    typer.echo(f"{len(res.added)} added, {len(res.unchanged)} unchanged -> {catalog}")


def catalog_list(
    catalog: CatalogOpt = DEFAULT_CATALOG,
    where: WhereOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """List missions: vehicle, start, duration [s], distance [m], quality problems and the
    status of each derived result."""
    with _catalog(catalog, create=False) as cat:
        frame = cat.missions(where)
    if as_json:
        echo_json([{k: _json_cell(v) for k, v in r.items()} for r in frame.to_dict("records")])
        return
    rows = [[_cell(r[c])[:12] if c == "mission_id" else _cell(r[c]) for c in LIST_COLUMNS]
            for r in frame.to_dict("records")]
    widths = [max([len(c)] + [len(r[j]) for r in rows]) for j, c in enumerate(LIST_COLUMNS)]
    typer.echo("  ".join(c.ljust(w) for c, w in zip(LIST_COLUMNS, widths, strict=True)))
    for r in rows:
        typer.echo("  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)))
    typer.echo(f"{len(rows)} mission(s)")


def catalog_show(
    mission: Annotated[str, typer.Argument(help="Mission id (a unique prefix) or name.")],
    catalog: CatalogOpt = DEFAULT_CATALOG,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Show one mission and every result recorded for it (files, errors, summaries)."""
    with _catalog(catalog, create=False) as cat:
        m = cat.mission(mission)
        root = cat.results_dir
    if as_json:
        echo_json(m)
        return
    for k, v in m.items():
        if k != "results":
            typer.echo(f"{k:<17} {_cell(v)}")
    for r in m["results"]:
        where = str(root / r["path"]) if r["path"] else r["error"]
        typer.echo(f"{r['kind']:<7} {r['status']:<6} {r['config'][:8]}  {where}")


# ---------------------------------------------------------------------------- batch
def _batch(kind: str):
    def command(
        catalog: CatalogOpt = DEFAULT_CATALOG,
        where: WhereOpt = None,
        scheduler: SchedulerOpt = None,
        workers: WorkersOpt = None,
        retry_failed: Annotated[bool, typer.Option(
            "--retry-failed", help="Also rerun missions whose earlier attempt failed.")] = False,
        as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    ) -> None:
        from auvlog.fleet.batch import run_batch
        with _catalog(catalog, create=False) as cat, _count_bar(kind, not as_json) as step:

            def progress(done: int, total: int, name: str, status: str) -> None:
                if step(total) and status == "failed":
                    typer.echo(f"\n{name}: failed", err=True)

            res = run_batch(cat, kind, where=where, scheduler=scheduler, workers=workers,
                            retry_failed=retry_failed, progress=progress)
        if as_json:
            echo_json(res.to_dict())
        else:
            for name, err in res.failures:
                typer.echo(f"failed {name}: {err}")
            typer.echo(f"{kind}: {res.ok} ok, {res.failed} failed, {res.skipped} already done "
                       f"({res.elapsed_s:.1f} s, {res.workers} workers)")
        if res.failed:
            raise typer.Exit(1)

    command.__doc__ = (f"{kind.capitalize()} every selected mission that lacks it (one Dask "
                       "task per mission; results recorded as they finish). Exit code 1 when "
                       "a mission failed (the others are done and recorded).")
    return command


# ---------------------------------------------------------------------------- campaign
def campaign(
    scenario: Annotated[Path | None, typer.Argument(
        help="Scenario file (default: scenarios/paper-eq53.toml, the paper's Tables 3-6).")
    ] = None,
    draws: Annotated[int, typer.Option("--draws", help="Number of drawn vehicles.")] = 100,
    vary: Annotated[Path | None, typer.Option(
        "--vary", help="TOML of auvlog.harness.Ranges fields (default: the harness ranges, "
        "docs/harness.md).")] = None,
    controllers: Annotated[str, typer.Option(
        "--controllers", help="Comma-separated: smc, ssc, smc-dob.")] = "smc,ssc,smc-dob",
    seed: Annotated[int, typer.Option("--seed", help="Seed of the first draw.")] = 0,
    per_task: Annotated[int | None, typer.Option(
        "--per-task", help="Draws per Dask task, flown in one compiled call (default 16).")
    ] = None,
    duration: Annotated[float | None, typer.Option(
        "--duration", help="Mission length [s] (default: the scenario's).")] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", help="HTML summary (default: <catalog stem>.results/campaigns/<id>.html).")
    ] = None,
    catalog: CatalogOpt = DEFAULT_CATALOG,
    scheduler: SchedulerOpt = None,
    workers: WorkersOpt = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Monte Carlo over misalignment, thrust loss, thruster constants and sensor noise: ITAE
    distributions per controller and axis, recorded in the catalogue, with an HTML summary."""
    from auvlog.fleet.campaign import DEFAULT_SCENARIO, load_ranges, run_campaign
    from auvlog.sim.scenario import load_scenario

    # inputs first: a bad scenario or spec leaves no catalogue behind
    load_scenario(scenario or DEFAULT_SCENARIO)
    ranges = load_ranges(vary)
    names = tuple(c.strip() for c in controllers.split(",") if c.strip())
    with _catalog(catalog) as cat, _count_bar("tasks", not as_json) as step:
        res = run_campaign(cat, scenario or DEFAULT_SCENARIO, draws=draws,
                           controllers=names, vary=ranges, seed=seed, draws_per_task=per_task,
                           duration_s=duration, scheduler=scheduler, workers=workers,
                           out=out, progress=lambda done, total: step(total))
    summary = res.summary()
    if as_json:
        echo_json({"campaign": res.campaign_id, "parquet": str(res.parquet),
                   "html": str(res.html), "elapsed_s": res.elapsed_s, "cpu_s": res.cpu_s,
                   "summary": summary.to_dict("records")})
        return
    typer.echo(f"campaign {res.campaign_id}: {res.tasks_run} task(s) run in "
               f"{res.elapsed_s:.1f} s on {res.workers} worker(s), {res.cpu_s:.1f} s of CPU")
    for r in summary.itertuples():
        spread = (f"median {r.median:.4g}  5-95 % [{r.p05:.4g}, {r.p95:.4g}] {r.unit}"
                  if r.held else "no ITAE: no draw held control")
        typer.echo(f"  {r.controller:<8} {r.axis:<6} held {r.held:>4} lost {r.lost:>4}  {spread}")
    typer.echo(f"wrote {res.parquet}\nwrote {res.html}")


# ---------------------------------------------------------------------------- fleet trend
def fleet_trend(
    vehicle: Annotated[str, typer.Option("--vehicle", help="Vehicle name (as in the vehicle "
                                         "file; `auvlog catalog list` shows them).")],
    out: Annotated[Path, typer.Option("--out", help="HTML page to write.")] = Path("fleet.html"),
    alpha: Annotated[float, typer.Option(
        "--alpha", help="False-alarm probability of the vehicle with no change (all its "
        "series together, Bonferroni).")] = 0.01,
    catalog: CatalogOpt = DEFAULT_CATALOG,
    as_json: Annotated[bool, typer.Option("--json", help="Print the change tests as JSON.")
                       ] = False,
) -> None:
    """Per thruster: fitted C_n, K_1, tau and the smoothed loss per unit thrust across
    missions with 95 % intervals; flags a degrading thruster and the mission it started."""
    from auvlog.fleet.trend import thruster_trends, write_trend_page
    with _catalog(catalog, create=False) as cat:
        res = thruster_trends(cat, vehicle, alpha=alpha)
    write_trend_page(res, str(out))
    if as_json:
        echo_json({"vehicle": vehicle, "out": str(out), "note": res.note,
                   "changes": res.changes.to_dict("records")})
        return
    typer.echo(res.note)
    for r in res.changes.itertuples():
        mark = "DEGRADING" if r.degrading else ("changed" if r.flagged else "-")
        typer.echo(f"  thruster {r.thruster} {r.quantity:<16} {mark:<9} p {r.p_value:.4f}  "
                   f"shift {r.shift:+.4g} from mission {r.start_mission}")
    typer.echo(f"wrote {out}")


def register(app: typer.Typer) -> None:
    """Add the ``catalog``, ``batch`` and ``fleet`` groups and the ``campaign`` command."""
    catalog_app.command("add", cls=Command)(handle_errors(catalog_add))
    catalog_app.command("list", cls=Command)(handle_errors(catalog_list))
    catalog_app.command("show", cls=Command)(handle_errors(catalog_show))
    for kind in ("ingest", "replay", "fit", "report"):
        batch_app.command(kind, cls=Command)(handle_errors(_batch(kind)))
    app.command("campaign", cls=Command)(handle_errors(campaign))
    fleet_app.command("trend", cls=Command)(handle_errors(fleet_trend))
    app.add_typer(catalog_app, name="catalog")
    app.add_typer(batch_app, name="batch")
    app.add_typer(fleet_app, name="fleet")
