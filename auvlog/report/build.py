"""Assemble the post-mission report: load, replay, fit, rerun, then figures and tables.

:func:`build_report` gathers everything auvlog knows about one mission into a
:class:`Report` (sections of text, tables and matplotlib figures, plus the warnings that
matter); :func:`write_report` writes it as one self-contained HTML page or a PDF, atomically.

Every step that needs something the log or the installation does not have (thruster
channels, the replay module, a tank test) degrades to a section that says what is missing
and what it would take; nothing here raises for a missing channel.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from auvlog import __version__
from auvlog.errors import AuvlogError, LogFormatError, TableError
from auvlog.fit.misalignment import motion_blocks
from auvlog.ingest.mavlink_reader import ardupilot_events
from auvlog.io import check_input
from auvlog.plausibility import gate_fitted
from auvlog.replay import ReplayResult, replay
from auvlog.report import figures as figs
from auvlog.report.ardupilot import ardupilot_sections, find_ardupilot
from auvlog.report.document import Notice, Report, Section
from auvlog.report.loading import LoadedLog, find_mapping, infer_gaps, load_log, nan_runs
from auvlog.report.sections import FORCE_CHANNELS, ReportContext, has_data, mission_sections, refusal_text
from auvlog.report.stream import (
    LogNumbers,
    display_every,
    long_parquet,
    read_full,
    release_memory,
    stream_log,
)
from auvlog.schema import N_THRUSTERS
from auvlog.sim.rerun import (
    CONTROLLER_NAMES,
    TRACKING_COLUMNS,
    rerun,
    scenario_from_log,
)
from auvlog.table import read_metadata
from auvlog.vehicle import Vehicle, load_vehicle

Progress = Callable[[str, int, int], None]
"""``progress(message, step, total)``: called before each long step (step counts from 1)."""


STREAM_MIN_ROWS = 200_000
"""A Parquet log with more rows is read a row group at a time (:mod:`auvlog.report.stream`),
so that memory stays flat."""

RERUN_MAX_ROWS = 400_000
"""Rows a rerun keeps (tracked channels and set-points only): a longer mission's reruns log
every k-th control tick (:func:`auvlog.sim.rerun.rerun`), so memory stays flat."""


FIT_R2_WARN = 0.98
FIT_CI_WARN = 0.10
"""A fitted constant whose 95 % half-interval exceeds this fraction of its value is poor."""


def _replay(ctx: ReportContext, smoother: bool,
            streamed: tuple[pq.ParquetFile, Path] | None) -> None:
    """Observer estimates (``ctx.estimates``) and the whole-log numbers (``ctx.numbers``):
    a replay (TD + gain observers and, with ``smoother``, the offline smoother), else the
    estimates recorded in the log (on-board, or a simulator's). ``streamed``: the open
    Parquet log and its path, replayed row group by row group
    (:func:`auvlog.report.stream.stream_log`; ``ctx.view`` then holds every k-th row and
    ``ctx.estimates`` those rows' estimates, ``ctx.frame`` is read after the misalignment
    fit); else the log in memory (``ctx.frame``), one chunk."""
    if streamed is None:
        res = _first_replay(ctx, lambda only: replay(
            ctx.frame, ctx.fitted, only=only, smoother=smoother and only in (None, "gain")))
        _use_estimates(ctx, res, None if res is None else res.frame)
        ctx.numbers.add(ctx.frame, ctx.estimates)
        ctx.numbers.finish()
    else:
        pf, path = streamed
        rows = pf.metadata.num_rows

        def attempt(only: str | None) -> ReplayResult | None:
            ctx.numbers = LogNumbers(display_every(rows), motion_blocks(rows))
            return stream_log(pf, path, ctx.numbers, {
                "vehicle": ctx.fitted, "only": only,
                "smoother": smoother and only in (None, "gain")})

        res = _first_replay(ctx, attempt)
        if res is None:  # the log alone (its on-board estimates, if any)
            ctx.numbers = LogNumbers(display_every(rows))
            stream_log(pf, path, ctx.numbers)
        ctx.view, shown_est = ctx.numbers.shown()
        _use_estimates(ctx, res, shown_est)
    if ctx.estimates is not None:
        _loss_columns(ctx)


def _first_replay(ctx: ReportContext, attempt: Callable[[str | None], ReplayResult | None]
                  ) -> ReplayResult | None:
    """``attempt(only)`` for both observer families, else the TD, else the gain observers
    alone: the first that runs (None: none; each failure said in ``ctx``)."""
    for only in (None, "td", "gain"):
        try:
            return attempt(only)
        except TableError:
            raise
        except AuvlogError as err:
            if only is None:
                ctx.warn("missing", f"observer replay: {err}", "loss")
        except (ValueError, np.linalg.LinAlgError) as err:
            ctx.warn("warning", f"observer replay failed: {err}", "loss")
    return None


def _use_estimates(ctx: ReportContext, res: ReplayResult | None,
                   est: pd.DataFrame | None) -> None:
    """The replay's estimates ``est`` (rows of ``ctx.shown``), its RMSE and warnings, into
    ``ctx``; without a replay the log's own estimates, if it records any."""
    if res is not None:
        ctx.estimates = est
        ctx.estimate_source = "replay" + (" + smoother" if res.smoother is not None else "")
        ctx.extra["replay_rmse"] = dict(res.rmse)
        ctx.extra["q_m_source"] = res.q_m_source
        for w in res.warnings or []:
            ctx.warn("warning" if _matters(w) else "info", f"replay: {w}", "loss")
        return
    frame = ctx.shown
    if any(c.startswith(("d_hat_", "loss_hat_", "F_hat_")) for c in frame.columns):
        ctx.estimates = frame
        ctx.estimate_source = "on-board (logged)"
        ctx.warn("info", "the report shows the observer estimates recorded in the log "
                 "(no replay)", "loss")
    else:
        ctx.warn("missing", "no observer estimates: the replay could not run and the log "
                 "records none (delivered forces, thrust loss and misalignment need them)",
                 "loss")


def _loss_columns(ctx: ReportContext) -> None:
    """The loss estimates the report shows (``ctx.loss_columns``) and the delivered thrust's
    column (``ctx.extra["F_column"]``)."""
    est, frame = ctx.estimates, ctx.shown
    cols: dict[str, str] = {}
    if any(has_data(est, f"loss_hat_{i}") for i in range(1, 5)):
        cols["gain observer"] = "loss_hat_{i}"
    for c in est.columns:
        m = re.fullmatch(r"loss_([A-Za-z]+)_1", c)
        if m and m.group(1) not in ("hat", "true"):
            label = {"smooth": "smoother", "smoothed": "smoother", "rts": "smoother"}.get(
                m.group(1), m.group(1))
            cols[label] = f"loss_{m.group(1)}_{{i}}"
    ctx.loss_columns = cols
    # Delivered thrust per thruster: the smoother's, else the observer's, else eq. (38) - loss.
    if any(has_data(est, f"F_smooth_{i}") for i in range(1, 5)):
        ctx.extra["F_column"] = "F_smooth_{i}"
    elif any(has_data(est, f"F_hat_{i}") for i in range(1, 5)):
        ctx.extra["F_column"] = "F_hat_{i}"
    elif cols:
        best = list(cols.values())[-1]
        extra = {}
        for i in range(1, N_THRUSTERS + 1):
            lc = best.format(i=i)
            if has_data(frame, f"n_{i}") and has_data(est, lc):
                n = frame[f"n_{i}"].to_numpy(dtype=float)
                extra[f"F_hat_{i}"] = ctx.fitted.thrusters.C_n[i - 1] * n * np.abs(n) - est[lc]
        if extra:
            ctx.estimates = est.assign(**extra)
            ctx.extra["F_column"] = "F_hat_{i}"
            ctx.extra["F_hat_note"] = "delivered thrust = C_n n|n| (eq. 38) minus the loss estimate"


_MATTERS = ("unobservable", "not observable", "weakly observable", "do not trust", "cannot",
            "poor", "diverg", "unreliable", "not identifiable", "ill-conditioned")


def _matters(message: str) -> bool:
    """A replay/fit note that belongs at the top of the page."""
    m = message.lower()
    return any(w in m for w in _MATTERS)


def _fit_misalignment(ctx: ReportContext) -> None:
    """Wrench-map least squares (auvlog.fit.misalignment) on the replay's d_hat; the
    identifiable gamma_i, l_i go into the fitted vehicle used by the reruns."""
    est = ctx.estimates
    if est is None or not all(has_data(est, f"d_hat_{k}") for k in (1, 3, 4, 5)):
        return
    if not all(ctx.has(c) for c in FORCE_CHANNELS):
        return
    try:
        from auvlog.fit.misalignment import misalignment_from_replay
    except ImportError:  # pragma: no cover - part of the package
        return
    try:
        if ctx.view is None:
            fit = misalignment_from_replay(ctx.frame, est, ctx.fitted)
        else:  # the blocks kept while the log streamed
            log, est = ctx.numbers.fit_rows()
            fit = misalignment_from_replay(log, est, ctx.fitted, rows=ctx.numbers.rows)
    except (AuvlogError, ValueError, np.linalg.LinAlgError) as err:
        ctx.warn("warning", f"misalignment fit failed: {err}", "misalignment")
        return
    ctx.extra["misalignment_fit"] = fit
    for note in fit.notes:
        ctx.warn("warning" if _matters(note) else "info", f"misalignment: {note}",
                 "misalignment")
    if any(fit.identifiable_gamma) or any(fit.identifiable_l):
        ctx.fitted = fit.vehicle(ctx.fitted, source=ctx.log.source)
    else:
        ctx.warn("warning", "misalignment: no γ_i or l_i is identifiable from this log; the "
                 "reruns keep the vehicle file's values", "misalignment")


def _gate(ctx: ReportContext) -> None:
    """The plausibility gate (auvlog.plausibility) between the fits and the reruns: a fitted
    value that is not plausible is refused, said, and replaced by the vehicle file's."""
    ctx.gate = gate_fitted(ctx.fitted, ctx.vehicle)
    ctx.fitted = ctx.gate.vehicle
    for r in ctx.gate.refused:
        value, used = refusal_text(r)
        ctx.warn("warning", f"implausible fitted {r.label} = {value} refused ({r.reason}); "
                 f"the reruns use the vehicle file's {used}", "rerun")


def _tank(ctx: ReportContext, tank: str | Path, mapping: str | Path | None) -> None:
    from auvlog.fit.tank import load_tank
    from auvlog.fit.thrust_curve import fit_thrust_curve

    path = Path(tank)
    # A given mapping is used as is; a discovered one is dropped if it is not a tank mapping
    # (column aliases then apply).
    tries: list[str | Path | None] = [mapping] if mapping else [find_mapping(path), None]
    err: AuvlogError | None = None
    for mp in dict.fromkeys(tries):
        try:
            data = load_tank(path, mapping=mp)
            fits = fit_thrust_curve(data, source=str(path))
        except AuvlogError as e:
            err = err or e
            continue
        break
    else:
        ctx.warn("warning", f"tank fit failed: {err}", "constants")
        return
    if mp is not None and not mapping:
        ctx.warn("info", f"tank mapping {Path(mp).name} found beside the tank file and used "
                 "(--tank-map gives another)", "constants")
    ctx.tank_fits = fits
    C_n = list(ctx.fitted.thrusters.C_n)
    ids = [k for k in fits if str(k).isdigit() and 1 <= int(str(k)) <= N_THRUSTERS]
    if ids:
        for k in ids:
            C_n[int(str(k)) - 1] = fits[k].C_n_eq38
    elif len(fits) == 1:
        (only,) = fits.values()
        C_n = [only.C_n_eq38] * N_THRUSTERS
        ctx.extra["tank_all"] = (f"tank file has one thruster ({only.thruster}): its C_n is used "
                                 f"for all {N_THRUSTERS}")
    ctx.fitted = ctx.fitted.with_values(thrusters={"C_n": tuple(C_n)})
    for k, f in fits.items():
        lo, hi = f.C_n_eq38_ci95
        rel = (hi - lo) / 2 / f.C_n_eq38 if f.C_n_eq38 else math.inf
        if f.r2 < FIT_R2_WARN or rel > FIT_CI_WARN:
            ctx.warn("warning", f"poor thrust-curve fit for thruster {k}: R² {f.r2:.3f}, "
                     f"C_n ± {100 * rel:.0f} %", "constants")


def gather_notices(run: list[Notice], sections: list[Section]) -> list[Notice]:
    """The page's top list: every warning, then every missing input, then the notes, of the
    run (``run``) and those a section noted itself (a section's info stays under it only).
    Each section gets the run's notices that name it ahead of its own, and a complete section
    missing an input becomes partial."""
    order = {"warning": 0, "missing": 1, "info": 2}
    own = [n for s in sections for n in s.notes if n.level != "info"]
    by_level = sorted(run, key=lambda n: order[n.level])
    for s in sections:
        s.notes = [n for n in by_level if n.section == s.key] + s.notes
        if s.status == "ok" and any(n.level == "missing" for n in s.notes):
            s.status = "partial"
    return sorted(run + own, key=lambda n: order[n.level])


def build_report(
    log: Any,
    vehicle: Vehicle | str | Path | None = None,
    tank: str | Path | None = None,
    progress: Progress | None = None,
    *,
    mapping: str | Path | None = None,
    tank_mapping: str | Path | None = None,
    controllers: tuple[str, ...] = CONTROLLER_NAMES,
    smoother: bool = True,
    title: str | None = None,
    compare_params: str | Path | None = None,
) -> Report:
    """Build the post-mission report of ``log``.

    ``log``: a canonical Parquet table, a raw CSV or MCAP log (ingested with ``mapping``, by
    default ``<stem>.map.toml`` beside it), an ``IngestResult`` or a DataFrame. ``vehicle``:
    vehicle file or :class:`Vehicle` (default the bundled AUV-R). ``tank``: a tank test to fit
    the thrust curve (eq. 38) from; the fitted C_n is used for the replay and the reruns.
    ``smoother``: also run the offline loss smoother in the replay (slower, better loss).
    ``compare_params``: another ArduPilot log whose parameters the Parameters section
    compares with the log's. ``progress(message, step, total)`` is called before each long
    step.
    """
    total = 6
    step = 0

    def tick(msg: str) -> None:
        nonlocal step
        step += 1
        if progress is not None:
            progress(msg, min(step, total), total)

    veh = vehicle if isinstance(vehicle, Vehicle) else load_vehicle(vehicle)
    baseline = None if compare_params is None else ardupilot_events(
        check_input(compare_params, LogFormatError))
    baseline_name = Path(str(compare_params)).name
    tick("reading the log")
    path = long_parquet(log, STREAM_MIN_ROWS)
    streamed = None
    if path is None:
        loaded = load_log(log, mapping=mapping, vehicle=veh)
        columns = list(loaded.frame.columns)
    else:  # read a row group at a time by the replay below
        pf, meta = read_metadata(path)
        streamed = (pf, path)
        loaded = LoadedLog(pd.DataFrame(), path.name, meta, meta.get("quality"),
                           meta.get("start_time_utc"))
        columns = pf.schema_arrow.names
    if "t" not in columns or (path is None and len(loaded.frame) < 2):
        raise LogFormatError("the log has no time column 't' or fewer than 2 rows",
                             path=loaded.source)
    ctx = ReportContext(log=loaded, vehicle=veh, fitted=veh, gaps=[])
    # files found beside the log are used, and said so (docs/report.md)
    if loaded.metadata.get("mapping_found"):
        ctx.warn("info", f"mapping {loaded.metadata['mapping_found']} found beside the log and "
                 "used (--map gives another)", "quality")
    if loaded.metadata.get("mapping_default"):
        ctx.warn("warning", f"no mapping given: the bundled ArduSub mapping "
                 f"{loaded.metadata['mapping_default']} was used (a BlueROV2's: depth from "
                 "BARO[1]; check it fits this vehicle, --map gives another)", "quality")
    if loaded.metadata.get("truth_file"):
        ctx.warn("info", f"truth {loaded.metadata['truth_file']} found beside the log: the "
                 "estimates are scored against it", "loss")

    if tank is not None:
        tick("fitting the thrust curve")
        _tank(ctx, tank, tank_mapping)
    else:
        tick("no tank test given")
    tick("replaying the observers" + (" and the smoother" if smoother else ""))
    _replay(ctx, smoother, streamed)
    _fit_misalignment(ctx)
    if streamed is not None:  # after the fit: its peak and these columns' do not stack
        release_memory()
        loaded.frame = read_full(*streamed)
    q = loaded.quality or {}
    gaps = [tuple(map(float, g)) for g in q.get("gaps", [])] if q else infer_gaps(ctx.frame)
    ctx.gaps = gaps + [g for g in nan_runs(ctx.frame, ("u", "psi", "z", "theta"))
                       if g not in gaps]
    if ctx.view is not None:
        ctx.warn("info", f"long log ({ctx.numbers.rows:,} rows): read a row group at a time; "
                 f"the figures draw one row in {ctx.numbers.every}, the numbers read every "
                 "row", "summary")
    _gate(ctx)
    try:
        ctx.scenario = scenario_from_log(ctx.frame, first=ctx.numbers.first)
    except AuvlogError as err:
        ctx.warn("missing", f"no rerun: {err}", "rerun")
    if ctx.scenario is not None:
        for n in ctx.scenario.notes:
            ctx.warn("info", n, "rerun")

        def rp(msg: str) -> None:
            if progress is not None:
                progress(msg, min(step, total), total)

        tick("rerunning the controllers")
        try:
            ctx.reruns = rerun(loaded.frame, ctx.fitted, controllers, scenario=ctx.scenario,
                               progress=rp, max_rows=RERUN_MAX_ROWS, columns=TRACKING_COLUMNS)
            every = max((r.metadata["log_every_ticks"] for r in ctx.reruns.values()),
                        default=1)
            if every > 1:
                ctx.warn("info", f"long mission: the reruns log every {every}th control tick "
                         "(their ITAE is the trapezoid over those rows)", "rerun")
        except AuvlogError as err:
            ctx.warn("missing", f"no rerun: {err}", "rerun")
    else:
        tick("no rerun")
    tick("drawing the figures")
    with figs.style():
        sections = mission_sections(ctx)

        ap, why = find_ardupilot(log, loaded.metadata)
        if ap is not None:
            sections[2:2] = ardupilot_sections(ap, ctx.warn, baseline, baseline_name)
        elif why:
            ctx.warn("missing", why, "quality")
        if ap is None and baseline is not None:
            ctx.warn("warning", f"parameters not compared with {baseline_name}: "
                     "the log is not an ArduPilot log", "quality")
    tick("report ready")
    warnings = gather_notices(ctx.warnings, sections)
    return Report(
        title=title or f"Post-mission report: {loaded.source}",
        source=loaded.source,
        generated_utc=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        warnings=warnings,
        sections=sections,
        metadata={
            "auvlog_version": __version__,
            "vehicle": veh.name,
            "vehicle_file": veh.source,
            "estimates": ctx.estimate_source or None,
            "tank": None if tank is None else str(tank),
            "controllers": list(controllers),
            "control_law": (next(iter(ctx.reruns.values())).metadata.get("control_law")
                            if ctx.reruns else None),
            "refused": [r.to_dict() for r in ctx.gate.refused] if ctx.gate else [],
            "lost_control_at_s": {k: r.metadata.get("lost_control_at_s")
                                  for k, r in ctx.reruns.items()},
        },
    )
