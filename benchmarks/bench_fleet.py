"""Fleet scale: a 1,000-draw Monte Carlo campaign, its scaling from 1 to 2 Dask workers, a
batch ingest over many missions, and a query of a 1,000-mission catalogue.

The campaign flies ``--draws`` draws (default 1000) of the paper's eq. (53) scenario (600 s)
with smc-dob on a LocalCluster of 2 single-threaded worker processes; ``campaign_s`` is its
wall time (after a warm-up that loads the compiled kernel in each worker; cluster start
excluded). The draws are the harness's with the thruster constants and motor map at the
vehicle file's values (:data:`HELD_RANGES`: misalignment, loss truth, tau, ESC limits and
sensor noise drawn), under which smc-dob flies the whole 600 s: with the full harness ranges
most draws lose control within seconds (docs/fleet.md) and cost next to nothing. ``--vary``
takes a TOML of ranges instead. ``scaling_2w`` is the wall-time ratio of ``--scaling-draws``
draws (default 200) on 1 and on 2 workers, each run twice in the order 1, 2, 2, 1 workers
(so that a drift of the host's speed cancels; halves would make the last task's share of a
run, which the other worker waits for, twice as large); ``scaling_2w_cpu`` the same ratio
computed from the worker processes' CPU time (1 worker's / the busier of the 2), what the
wall ratio would be with a core per worker and nothing else running. The batch ingests
``--missions`` logs (the first 60-600 s of field test 1, all different; cluster start
included). ``catalog_query_ms`` is the median time of a filtered ``missions`` query over
1,000 catalogued missions. Ends with

``RESULT campaign_draws=<n> campaign_s=<s> workers=2 scaling_2w=<x> batch_missions=<n>
batch_s=<s> catalog_query_ms=<ms> campaign_held=<n> scaling_2w_cpu=<x>
draw_cpu_s=<s> loadavg=<1 min>``
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from auvlog.harness import Ranges

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_logs"
HELD_RANGES = dataclasses.replace(Ranges(), C_n=0.0, K_1=0.0, K_2=0.0, K_n=0.0, J_m=0.0,
                                  R_a=0.0, K_e=0.0)
"""The harness ranges with thruster constants and motor map at the vehicle file's values."""


def loadavg() -> float:
    return os.getloadavg()[0]


def campaign_run(root: Path, draws: int, workers: int, ranges: Ranges, per_task: int | None,
                 duration_s: float | None, tag: str = "") -> dict[str, Any]:
    """One smc-dob campaign on ``workers`` fresh processes (its own catalogue, named by
    ``tag``): wall time, CPU time of the tasks and of each worker process [s], draws that
    held control."""
    from auvlog.fleet.batch import dask_client
    from auvlog.fleet.campaign import DEFAULT_SCENARIO, campaign_chunk, run_campaign
    from auvlog.fleet.catalog import Catalog
    from auvlog.sim import resolve_vehicle
    from auvlog.sim.scenario import load_scenario

    sc = load_scenario(DEFAULT_SCENARIO)
    nominal = resolve_vehicle(sc, None)
    with dask_client(workers=workers) as client:
        addrs = list(client.scheduler_info()["workers"])
        client.gather([client.submit(campaign_chunk, sc, nominal, "smc-dob", [10_000], ranges,
                                     1.0, workers=[a], pure=False) for a in addrs])
        cpu0 = client.run(time.process_time)
        load0 = loadavg()
        with Catalog(root / f"campaign-{workers}w-{draws}{tag}.duckdb") as cat:
            res = run_campaign(cat, draws=draws, controllers=("smc-dob",), vary=ranges,
                               draws_per_task=per_task, duration_s=duration_s,
                               scheduler=client.scheduler.address)
        cpu1 = client.run(time.process_time)
    return {"wall_s": res.elapsed_s, "task_cpu_s": res.cpu_s,
            "worker_cpu_s": [cpu1[a] - cpu0[a] for a in addrs],
            "held": int(res.frame["lost_control_at_s"].isna().sum()),
            "failed": int(res.frame["error"].notna().sum()),
            "load": (load0 + loadavg()) / 2}


def batch_seconds(root: Path, missions: int) -> float:
    from auvlog.fleet.batch import run_batch
    from auvlog.fleet.catalog import Catalog

    folder = root / "logs"
    folder.mkdir()
    lines = (SAMPLES / "field-test-1.csv").read_text().splitlines(keepends=True)
    for k in range(missions):
        rows = 600 + (5400 * k) // max(missions - 1, 1)
        (folder / f"m{k:03d}.csv").write_text("".join(lines[: rows + 1]))
        shutil.copy(SAMPLES / "field-test-1.map.toml", folder / f"m{k:03d}.map.toml")
    with Catalog(root / "batch.duckdb") as cat:
        cat.add([folder])
        res = run_batch(cat, "ingest", workers=2)
    if res.failed:
        raise SystemExit(f"batch failures: {res.failures}")
    return res.elapsed_s


def query_ms(root: Path, n: int = 1000) -> float:
    """Median time of ``missions(where)`` over a catalogue of ``n`` ingested missions."""
    import pandas as pd

    from auvlog.fleet.catalog import Catalog

    folder = root / "many"
    folder.mkdir()
    for k in range(n):
        (folder / f"m{k:04d}.csv").write_text(f"t[s],u[m/s]\n0,{k}\n")
    with Catalog(root / "many.duckdb") as cat:
        cat.add([folder])
        for m in cat.missions().itertuples():
            k = int(m.name[1:])
            cat.record(m.mission_id, "ingest", "c", status="ok", path="x", error=None,
                       elapsed_s=0.0, summary={"mission": {
                           "start_utc": (pd.Timestamp("2026-01-01")
                                         + pd.Timedelta(hours=k)).isoformat(),
                           "duration_s": float(k % 900), "distance_m": float(k % 700),
                           "rows": 6000, "rate_hz": 10.0, "quality_problems": k % 3,
                           "quality": "ok"}})
        times = []
        for _ in range(20):
            t0 = time.perf_counter()
            sel = cat.missions("vehicle = 'AUV-R' AND duration_s > 300 AND ingest = 'ok'")
            times.append(time.perf_counter() - t0)
        assert len(sel) > 0
    return 1e3 * statistics.median(times)


def _describe(tag: str, draws: int, r: dict[str, Any]) -> None:
    cpu = ", ".join(f"{c:.1f}" for c in r["worker_cpu_s"])
    print(f"campaign {tag}: {draws} draws smc-dob in {r['wall_s']:.1f} s wall, "
          f"{r['held']} held control, {r['failed']} failed; task CPU {r['task_cpu_s']:.1f} s "
          f"({r['task_cpu_s'] / draws:.3f} s a draw), worker CPU [{cpu}] s, "
          f"load {r['load']:.1f}", flush=True)


def main() -> None:
    from auvlog.fleet.campaign import load_ranges

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=1000, help="campaign draws (default 1000)")
    ap.add_argument("--scaling-draws", type=int, default=200,
                    help="draws of the 1- and 2-worker scaling runs (default 200)")
    ap.add_argument("--vary", type=Path, default=None,
                    help="TOML of harness ranges (default: HELD_RANGES)")
    ap.add_argument("--duration", type=float, default=None,
                    help="mission length [s] (default: the scenario's 600 s)")
    ap.add_argument("--per-task", type=int, default=None,
                    help="draws per task (default: the campaign's)")
    ap.add_argument("--missions", type=int, default=12, help="logs in the batch (default 12)")
    args = ap.parse_args()
    ranges = HELD_RANGES if args.vary is None else load_ranges(args.vary)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        q = query_ms(root)
        print(f"catalog query over 1000 missions: {q:.1f} ms (median of 20), "
              f"load {loadavg():.1f}", flush=True)
        b = batch_seconds(root, args.missions)
        print(f"batch ingest of {args.missions} missions on 2 workers: {b:.1f} s, "
              f"load {loadavg():.1f}", flush=True)
        # 1, 2, 2, 1 workers: a drift of the host's speed over the four runs (seen up to
        # 1.3x within minutes) cancels to first order
        runs = {}
        for k, w in enumerate((1, 2, 2, 1)):
            runs[k] = campaign_run(root, args.scaling_draws, w, ranges, args.per_task,
                                   args.duration, f"-{k}")
            _describe(f"{w} worker{'s' if w > 1 else ' '}", args.scaling_draws, runs[k])
        one = [runs[0], runs[3]]
        two = [runs[1], runs[2]]
        full = campaign_run(root, args.draws, 2, ranges, args.per_task, args.duration)
        _describe("2 workers", args.draws, full)
    scaling = sum(r["wall_s"] for r in one) / sum(r["wall_s"] for r in two)
    scaling_cpu = (sum(r["worker_cpu_s"][0] for r in one)
                   / sum(max(r["worker_cpu_s"]) for r in two))
    print(f"RESULT campaign_draws={args.draws} campaign_s={full['wall_s']:.1f} workers=2 "
          f"scaling_2w={scaling:.2f} batch_missions={args.missions} batch_s={b:.1f} "
          f"catalog_query_ms={q:.1f} campaign_held={full['held']} "
          f"scaling_2w_cpu={scaling_cpu:.2f} draw_cpu_s={full['task_cpu_s'] / args.draws:.3f} "
          f"loadavg={full['load']:.1f}")


if __name__ == "__main__":
    main()
