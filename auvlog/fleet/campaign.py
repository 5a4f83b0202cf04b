"""Monte Carlo campaigns: ITAE (eq. 54) distributions per controller and axis over drawn
vehicles (misalignment, thrust loss, thruster constants) and sensor-noise realisations.

Draw ``k`` of a campaign is the plant of :func:`auvlog.harness.draw` at seed ``seed + k``
(the harness ranges, or a ``--vary`` TOML of :class:`~auvlog.harness.Ranges` fields) with
the scenario's measurement noise seeded ``seed + k``; every controller flies the same draws.
Draws are batched ``draws_per_task`` to a Dask task, flown in one compiled batched call
(:func:`auvlog.sim.simulate_itae`) on one numba thread: the Dask workers (one process of one
thread per core) are the parallelism. The client records each task's rows in the catalogue
(one INSERT) as it finishes, so an interrupted campaign resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np
import pandas as pd

from auvlog.controllers import CONTROLLERS
from auvlog.fleet.catalog import Catalog, utc_now
from auvlog.fleet.errors import CampaignError
from auvlog.harness import Ranges, draw
from auvlog.io import atomic_write, read_toml
from auvlog.provenance import sha256
from auvlog.sim import resolve_vehicle, simulate_itae
from auvlog.sim.scenario import Scenario, load_scenario
from auvlog.vehicle import REPO_ROOT, Vehicle

DEFAULT_SCENARIO = REPO_ROOT / "scenarios" / "paper-eq53.toml"
"""The paper's Tables 3-6 configuration, eq. (53)."""
AXES = ("u", "psi", "theta", "z")
AXIS_UNITS = {"u": "m/s s^2", "psi": "rad s^2", "theta": "rad s^2", "z": "m s^2"}
DRAWS_PER_TASK = 16
"""Default draws per task: a multiple of the simulator's noise chunk (``sim.NOISE_CHUNK``),
small enough that the last tasks leave no worker idle for long (~2 s at 0.12 s a draw)."""
Progress = Callable[[int, int], None]
"""``progress(tasks_done, tasks_total)``."""


def load_ranges(path: str | Path | None) -> Ranges:
    """A :class:`~auvlog.harness.Ranges` from a TOML of its fields (top-level keys; numbers
    for fractions and probabilities, ``[lo, hi]`` for ranges); ``None``: the defaults."""
    if path is None:
        return Ranges()
    data, _ = read_toml(path, CampaignError)
    defaults = Ranges()
    known = {f.name for f in dataclasses.fields(Ranges)}
    values: dict[str, Any] = {}
    for key, v in data.items():
        if key not in known:
            raise CampaignError(f"unknown range, expected one of {', '.join(sorted(known))}",
                                path=path, field=key)
        d = getattr(defaults, key)
        if isinstance(d, tuple):
            ok = isinstance(v, list) and v and all(isinstance(x, int | float)
                                                   and not isinstance(x, bool) for x in v)
            if not ok or (len(d) == 2 and key not in ("log_rates_hz", "speeds_m_s")
                          and (len(v) != 2 or v[0] > v[1])):
                raise CampaignError("expected a list of numbers ([lo, hi] for a range)",
                                    path=path, field=key)
            values[key] = tuple(float(x) for x in v)
        else:
            if not isinstance(v, int | float) or isinstance(v, bool) or v < 0 \
                    or not math.isfinite(v):
                raise CampaignError("expected a number >= 0", path=path, field=key)
            values[key] = float(v)
    return dataclasses.replace(defaults, **values)


def campaign_chunk(scenario: Scenario, nominal: Vehicle, controller: str, seeds: list[int],
                   ranges: Ranges, duration_s: float | None) -> dict[str, Any]:
    """One task (worker side): the plants of ``seeds`` flown by ``controller`` in one batched
    :func:`~auvlog.sim.simulate_itae` call on one numba thread (prange threads inside a Dask
    worker would compete with the other workers for the cores). Returns ``itae`` (n, 4)
    (eq. 54, :data:`AXIS_UNITS`), ``lost`` (n,) [s] (NaN: held) and ``cpu_s``, the task's
    CPU time [s]."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    t0 = time.thread_time()
    try:
        plants = [draw(s, ranges, nominal).plant for s in seeds]
        batch = simulate_itae(scenario, controller, plants, vehicle=nominal, seeds=seeds,
                              noise=True, uncertainty=True, duration_s=duration_s)
    finally:
        numba.set_num_threads(threads)
    return {"itae": batch.itae, "lost": batch.lost_control_at_s,
            "cpu_s": time.thread_time() - t0}


@dataclass
class CampaignResult:
    """A finished campaign: its id, per-draw ITAE ``frame``, files and timing (``elapsed_s``
    wall and ``cpu_s`` CPU time [s] of the tasks run by this call)."""

    campaign_id: str
    frame: pd.DataFrame
    parquet: Path
    html: Path
    elapsed_s: float
    cpu_s: float
    tasks_run: int
    workers: int

    def summary(self) -> pd.DataFrame:
        return itae_summary(self.frame)


def run_campaign(catalog: Catalog, scenario: str | Path = DEFAULT_SCENARIO, *, draws: int,
                 controllers: Sequence[str] = ("smc", "ssc", "smc-dob"),
                 vary: Ranges | str | Path | None = None, seed: int = 0, draws_per_task: int | None = None,
                 duration_s: float | None = None, scheduler: str | None = None,
                 workers: int | None = None, out: str | Path | None = None,
                 progress: Progress | None = None) -> CampaignResult:
    """Run (or resume, or return, when finished) a campaign; record it in ``catalog``.

    ``vary``: the ranges of the draws, or a TOML of them (:func:`load_ranges`);
    ``draws_per_task`` default :data:`DRAWS_PER_TASK`.
    Writes the per-draw table to ``<results>/campaigns/<id>.parquet`` and the HTML summary
    to ``out`` (default ``<results>/campaigns/<id>.html``)."""
    from distributed import as_completed

    from auvlog.fleet.batch import dask_client

    draws_per_task = DRAWS_PER_TASK if draws_per_task is None else draws_per_task
    if draws < 1 or draws_per_task < 1:
        raise CampaignError("must be >= 1", field="--draws" if draws < 1 else "--per-task")
    bad = [c for c in controllers if c not in CONTROLLERS]
    if bad or not controllers:
        raise CampaignError(f"unknown controller {bad[0] if bad else ''!r}, expected some of "
                            f"{', '.join(CONTROLLERS)}", field="--controllers")
    sc = load_scenario(scenario)
    dur = sc.duration_s if duration_s is None else float(duration_s)
    if not dur > 0:
        raise CampaignError("must be > 0 s", field="--duration")
    ranges = vary if isinstance(vary, Ranges) else load_ranges(vary)
    ranges_json = json.dumps(dataclasses.asdict(ranges), sort_keys=True)
    cid = hashlib.sha256(json.dumps([sha256(scenario), list(controllers), draws, seed,
                                     draws_per_task, dur, ranges_json]).encode()).hexdigest()[:16]
    con = catalog.con
    if not con.execute("SELECT 1 FROM campaigns WHERE campaign_id = ?", [cid]).fetchone():
        con.execute("INSERT INTO campaigns VALUES (?, ?, ?, ?, ?, ?, ?, ?, 'running', NULL, "
                    "NULL, ?, NULL)", [cid, str(Path(scenario).resolve()), ",".join(controllers),
                                       draws, seed, draws_per_task, dur, ranges_json, utc_now()])
    have = {(c, k) for c, k in con.execute(
        "SELECT DISTINCT controller, chunk FROM campaign_itae WHERE campaign_id = ?",
        [cid]).fetchall()}
    chunks = [(ctl, k, list(range(seed + k * draws_per_task,
                                  seed + min((k + 1) * draws_per_task, draws))))
              for k in range(math.ceil(draws / draws_per_task)) for ctl in controllers
              if (ctl, k) not in have]
    t0 = time.perf_counter()
    n_workers, cpu_s = 0, 0.0
    if chunks:
        with dask_client(scheduler, workers) as client:
            n_workers = len(client.scheduler_info()["workers"])
            nominal = resolve_vehicle(sc, None)
            futs = {client.submit(campaign_chunk, sc, nominal, ctl, seeds, ranges, duration_s,
                                  pure=False): (ctl, k, seeds) for ctl, k, seeds in chunks}
            for i, fut in enumerate(as_completed(futs), 1):
                ctl, k, seeds = futs[fut]
                try:
                    res, error = fut.result(), None
                    cpu_s += res["cpu_s"]
                except Exception as err:  # a simulation error or a task lost with its workers
                    res = {"itae": np.full((len(seeds), 4), np.nan),
                           "lost": np.full(len(seeds), np.nan)}
                    error = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
                _insert_chunk(con, cid, k, seed, ctl, seeds, res["itae"], res["lost"], error)
                if progress:
                    progress(i, len(chunks))
    elapsed = time.perf_counter() - t0
    frame = con.execute("SELECT * FROM campaign_itae WHERE campaign_id = ? "
                        "ORDER BY controller, draw", [cid]).df()
    root = catalog.results_dir / "campaigns"
    parquet = root / f"{cid}.parquet"
    atomic_write(parquet, lambda tmp: frame.to_parquet(tmp, index=False))
    html = Path(out) if out is not None else root / f"{cid}.html"
    from auvlog.fleet.pages import campaign_page

    meta = {"campaign": cid, "scenario": sc.name, "draws": draws, "seed": seed,
            "duration_s": dur, "controllers": ",".join(controllers), "ranges": ranges_json}
    campaign_page(frame, itae_summary(frame), AXIS_UNITS, meta, html)
    con.execute("UPDATE campaigns SET status = 'done', path = ?, html = ?, "
                "elapsed_s = coalesce(elapsed_s, 0) + ? WHERE campaign_id = ?",
                [str(parquet.relative_to(catalog.results_dir)), str(html.resolve()), elapsed, cid])
    return CampaignResult(cid, frame, parquet, html, elapsed, cpu_s, len(chunks), n_workers)


def _insert_chunk(con: Any, cid: str, chunk: int, seed: int, controller: str, seeds: list[int],
                  itae: np.ndarray, lost: np.ndarray, error: str | None) -> None:
    """A task's rows into ``campaign_itae`` in one statement (DuckDB's executemany costs
    ~5 ms of CPU per row)."""
    rows = [(cid, chunk, s - seed, s, controller, *map(float, row), float(t), error)
            for s, row, t in zip(seeds, itae, lost, strict=True)]
    con.execute("INSERT INTO campaign_itae VALUES "
                + ", ".join(["(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"] * len(rows)),
                [v for r in rows for v in r])


def itae_summary(frame: pd.DataFrame) -> pd.DataFrame:
    """Per controller and axis: draws held, lost, median, 5 % and 95 % quantiles and mean of
    the ITAE over the draws that held control (SI, :data:`AXIS_UNITS`)."""
    rows = []
    for ctl, g in frame.groupby("controller", sort=False):
        held = g[g["lost_control_at_s"].isna() & g["error"].isna()]
        for a in AXES:
            x = held[f"itae_{a}"].to_numpy(dtype=float)
            x = x[np.isfinite(x)]
            q = np.quantile(x, [0.05, 0.5, 0.95]) if x.size else [math.nan] * 3
            rows.append({"controller": ctl, "axis": a, "unit": AXIS_UNITS[a],
                         "held": len(held), "lost": int(g["lost_control_at_s"].notna().sum()),
                         "failed": int(g["error"].notna().sum()),
                         "median": q[1], "p05": q[0], "p95": q[2],
                         "mean": float(x.mean()) if x.size else math.nan})
    return pd.DataFrame(rows)
