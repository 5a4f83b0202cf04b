"""Ingest throughput on generated data, each figure beside a naive baseline in the same run.

    python benchmarks/bench_ingest.py [--rows 500000] [--msgs 300000]

CSV: a 30-column numeric CSV (epoch-ms time + 29 channels) through ``auvlog.ingest`` vs a
``csv.reader`` loop converting every cell. MCAP: JSON messages (10 numeric fields, nested)
through ``auvlog.ingest`` vs ``mcap.reader.make_reader`` + ``json.loads`` + per-message
dict appends. Peak memory: the MCAP ingest's peak RSS in a fresh process, for the file and
for one twice as long (streaming: the peak should not double). Ends with one line
``RESULT csv_rows_per_s=<n> mcap_msgs_per_s=<n> peak_mb=<n>``.
"""

from __future__ import annotations

import argparse
import csv
import json
import multiprocessing as mp
import resource
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv
from mcap.reader import make_reader
from mcap.writer import Writer

from auvlog.ingest import ingest
from auvlog.ingest.mapping import mapping_from_dict

CHANNELS = ["u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi",
            *[f"{k}_{i}" for k in ("n", "V", "I") for i in range(1, 5)],
            "X", "Z", "M", "N", "u_d"]
FIELDS = [("twist.u", "u"), ("twist.v", "v"), ("twist.w", "w"), ("twist.q", "q"),
          ("twist.r", "r"), ("pose.x", "x"), ("pose.y", "y"), ("pose.depth", "z"),
          ("pose.pitch", "theta"), ("pose.yaw", "psi")]


def make_csv(path: Path, rows: int) -> dict:
    rng = np.random.default_rng(0)
    cols = {"stamp_ms": 1_717_236_000_000 + np.arange(rows, dtype=np.int64) * 20}
    for c in CHANNELS:
        cols[f"col_{c}"] = np.round(rng.normal(0, 0.3, rows), 5)
    pcsv.write_csv(pa.table(cols), path)
    return {"time": {"column": "stamp_ms", "format": "epoch_ms"},
            "channels": {c: {"column": f"col_{c}"} for c in CHANNELS}}


def make_mcap(path: Path, msgs: int) -> dict:
    rng = np.random.default_rng(1)
    vals = np.round(rng.normal(0, 0.3, (msgs, len(FIELDS))), 5)
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("nav", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/nav/state", "json", sid)
        for k in range(msgs):
            v = vals[k]
            msg = {"twist": {"u": v[0], "v": v[1], "w": v[2], "q": v[3], "r": v[4]},
                   "pose": {"x": v[5], "y": v[6], "depth": v[7], "pitch": v[8], "yaw": v[9]}}
            ns = 1_717_236_000_000_000_000 + k * 50_000_000
            w.add_message(cid, log_time=ns, publish_time=ns, data=json.dumps(msg).encode())
        w.finish()
    return {"channels": {c: {"source": f"/nav/state:{p}"} for p, c in FIELDS}}


def naive_csv(path: Path, limit: int) -> float:
    t0 = time.perf_counter()
    n = 0
    with path.open(newline="") as f:
        rd = csv.reader(f)
        names = next(rd)
        cols: dict[str, list[float]] = {k: [] for k in names}
        for row in rd:
            for k, v in zip(names, row, strict=True):
                cols[k].append(float(v))
            n += 1
            if n >= limit:
                break
    return n / (time.perf_counter() - t0)


def naive_mcap(path: Path, limit: int) -> float:
    t0 = time.perf_counter()
    n = 0
    rows: list[dict] = []
    with path.open("rb") as f:
        for _, _, m in make_reader(f).iter_messages(log_time_order=False):
            d = json.loads(m.data)
            rows.append({"t": m.log_time, **d["twist"], **d["pose"]})
            n += 1
            if n >= limit:
                break
    return n / (time.perf_counter() - t0)


def best_of(fn, repeat: int = 3) -> float:
    return min(_timed(fn) for _ in range(repeat))


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _hwm_kb() -> int:
    """Peak resident set of this process, kB (VmHWM; reset by exec, unlike ru_maxrss)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _peak_child(path: str, mapping: dict, q) -> None:
    before = _hwm_kb()
    ingest(path, mapping_from_dict(mapping))
    q.put((before, _hwm_kb()))


def peak_mb(path: Path, mapping: dict) -> tuple[float, float]:
    """(baseline RSS after imports, peak RSS during ingest), MB, in a fresh process."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_peak_child, args=(str(path), mapping, q))
    p.start()
    before, after = q.get()
    p.join()
    return before / 1024, after / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=500_000)
    ap.add_argument("--msgs", type=int, default=300_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        csv_path, mcap_path, mcap2 = tmp / "b.csv", tmp / "b.mcap", tmp / "b2.mcap"
        csv_map = mapping_from_dict(make_csv(csv_path, args.rows))
        mcap_dict = make_mcap(mcap_path, args.msgs)
        make_mcap(mcap2, 2 * args.msgs)
        mcap_map = mapping_from_dict(mcap_dict)
        mb = csv_path.stat().st_size / 2**20
        print(f"CSV  {args.rows} rows x 30 columns, {mb:.0f} MB")
        csv_rate = args.rows / best_of(lambda: ingest(csv_path, csv_map))
        base = naive_csv(csv_path, min(args.rows, 100_000))
        print(f"  auvlog ingest     {csv_rate:>12,.0f} rows/s")
        print(f"  csv.reader loop   {base:>12,.0f} rows/s   ({csv_rate / base:.0f}x)")
        print(f"MCAP {args.msgs} JSON messages, {mcap_path.stat().st_size / 2**20:.0f} MB")
        mcap_rate = args.msgs / best_of(lambda: ingest(mcap_path, mcap_map))
        base = naive_mcap(mcap_path, min(args.msgs, 100_000))
        print(f"  auvlog ingest     {mcap_rate:>12,.0f} msgs/s")
        print(f"  make_reader+json  {base:>12,.0f} msgs/s   ({mcap_rate / base:.1f}x)")
        b1, p1 = peak_mb(mcap_path, mcap_dict)
        b2, p2 = peak_mb(mcap2, mcap_dict)
        print(f"  peak RSS: {p1:.0f} MB for {args.msgs} msgs, {p2:.0f} MB for {2 * args.msgs} "
              f"(after imports {b1:.0f} MB; growth {p1 - b1:.0f} -> {p2 - b2:.0f} MB)")
    print(f"RESULT csv_rows_per_s={csv_rate:.0f} mcap_msgs_per_s={mcap_rate:.0f} peak_mb={p1:.0f}")


if __name__ == "__main__":
    main()
