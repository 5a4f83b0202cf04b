"""Fleet scale: a Monte Carlo campaign on 1 and 2 Dask workers, a batch ingest over many
missions, and a query of a 1,000-mission catalogue.

The campaign runs ``--draws`` draws (default 6) of the paper's eq. (53) scenario for the
three controllers on a LocalCluster of 1, then 2, worker processes (after a warm-up that
loads the compiled kernel in each worker); ``campaign_s`` is the 2-worker time *extrapolated
linearly* to 1,000 draws (per-draw cost x 1000; cluster start excluded), and
``scaling_2w`` the 1-worker / 2-worker time ratio. The batch ingests ``--missions`` logs
(the first 60-600 s of field test 1, all different). ``catalog_query_ms`` is the median
time of a filtered ``missions`` query over 1,000 catalogued missions. Ends with

``RESULT campaign_draws=1000 campaign_s=<s> workers=2 scaling_2w=<x> batch_missions=<n>
batch_s=<s> catalog_query_ms=<ms>`` (campaign_s extrapolated from the draws measured).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_logs"
CONTROLLERS = ("smc", "ssc", "smc-dob")


def campaign_seconds(root: Path, draws: int, workers: int, duration_s: float | None,
                     per_task: int) -> float:
    """Wall time of the campaign's tasks on ``workers`` processes (cluster start excluded)."""
    from auvlog.fleet.batch import dask_client
    from auvlog.fleet.campaign import campaign_chunk, run_campaign
    from auvlog.fleet.catalog import Catalog
    from auvlog.harness import Ranges

    with dask_client(workers=workers) as client:
        # warm-up: every worker loads the compiled closed loop once
        client.gather([client.submit(campaign_chunk, str(REPO / "scenarios" / "paper-eq53.toml"),
                                     c, [10_000 + w], Ranges(), 1.0, pure=False)
                       for w in range(workers) for c in ("smc",)])
        with Catalog(root / f"campaign-{workers}w.duckdb") as cat:
            res = run_campaign(cat, draws=draws, controllers=CONTROLLERS,
                               draws_per_task=per_task, duration_s=duration_s,
                               scheduler=client.scheduler.address)
    return res.elapsed_s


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=6, help="draws measured (default 6)")
    ap.add_argument("--duration", type=float, default=None,
                    help="mission length [s] (default: the scenario's 600 s)")
    ap.add_argument("--per-task", type=int, default=2, help="draws per task (default 2)")
    ap.add_argument("--missions", type=int, default=12, help="logs in the batch (default 12)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        q = query_ms(root)
        print(f"catalog query over 1000 missions: {q:.1f} ms (median of 20)", flush=True)
        b = batch_seconds(root, args.missions)
        print(f"batch ingest of {args.missions} missions on 2 workers: {b:.1f} s", flush=True)
        t1 = campaign_seconds(root, args.draws, 1, args.duration, args.per_task)
        print(f"campaign {args.draws} draws x 3 controllers, 1 worker: {t1:.1f} s", flush=True)
        t2 = campaign_seconds(root, args.draws, 2, args.duration, args.per_task)
        per_draw = t2 / args.draws
        print(f"campaign {args.draws} draws x 3 controllers, 2 workers: {t2:.1f} s "
              f"({per_draw:.2f} s per draw of 3 runs; 1000 draws extrapolated linearly)")
    print(f"RESULT campaign_draws=1000 campaign_s={1000 * per_draw:.0f} workers=2 "
          f"scaling_2w={t1 / t2:.2f} batch_missions={args.missions} batch_s={b:.1f} "
          f"catalog_query_ms={q:.1f}")


if __name__ == "__main__":
    main()
