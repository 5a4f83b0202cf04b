"""Ingest throughput and memory on realistic logs, beside the plain library reads of the same
files in the same run.

    python benchmarks/bench_ingest.py [--rows 500000] [--mcap-copies 7] [--hours 10]
                                      [--repeat 5]

CSV: ``sample_logs/field-test-1.csv`` (speed in knots, heading in degrees 0..360, rpm, mV,
a few duplicated stamps, empty cells and a gap) tiled to ``--rows`` rows, through
``auvlog.ingest.ingest`` with its mapping (unit conversion, de-duplication, quality report,
SHA-256) vs ``pyarrow.csv.read_csv`` and ``pandas.read_csv`` of the same file (parsing only).
MCAP: ``sample_logs/field-test-2.mcap`` (nested JSON on six topics, arrays, headings in
degrees, jitter, set-points on change) copied end to end ``--mcap-copies`` times, through
``ingest`` vs ``mcap``'s ``iter_messages`` + ``json.loads`` of every message. Times are
medians of ``--repeat`` interleaved runs.
Memory: a ``--hours`` h log at 100 Hz (3.6 M rows for 10 h, written in chunks) through
``ingest_to_parquet`` in a fresh process, peak RSS (VmHWM) beside ``pyarrow.csv.read_csv``
of the same file in another.

Ends with ``RESULT csv_rows_per_s= csv_vs_pyarrow= mcap_msgs_per_s= mcap_vs_iter_json=
peak_mb=`` (wall clock), then the same on CPU time (``csv_cpu_vs_pyarrow``,
``mcap_msgs_per_cpu_s``: what an idle machine would show) and ``pyarrow_peak_mb``.
``csv_vs_pyarrow`` is ingest time / read_csv time (1.0 = as fast as parsing alone),
``mcap_vs_iter_json`` is ingest throughput / iter_messages + json.loads throughput.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pcsv
from mcap.reader import make_reader
from mcap.writer import Writer

from auvlog.ingest import ingest
from auvlog.ingest.mapping import load_mapping

LOGS = Path(__file__).resolve().parents[1] / "sample_logs"
CSV_LOG, CSV_MAP = LOGS / "field-test-1.csv", LOGS / "field-test-1.map.toml"
MCAP_LOG, MCAP_MAP = LOGS / "field-test-2.mcap", LOGS / "field-test-2.map.toml"


def write_realistic_csv(path: Path, rows: int, rate_hz: float = 10.0,
                        chunk_rows: int = 200_000) -> Path:
    """field-test-1.csv tiled to ``rows`` rows at ``rate_hz`` (its stamps rescaled, its
    duplicated stamps, empty cells and gap kept in every tile), written in chunks."""
    tile = pcsv.read_csv(CSV_LOG, convert_options=pcsv.ConvertOptions(
        column_types={"stamp_ms": pa.int64()}))
    stamp = tile["stamp_ms"].to_numpy()
    rel = np.round((stamp - stamp[0]) * 10.0 / rate_hz).astype(np.int64)
    span = int(rel[-1]) + round(1000 / rate_hz)
    rest = tile.drop_columns(["stamp_ms"])
    with pcsv.CSVWriter(path, tile.schema,
                        write_options=pcsv.WriteOptions(quoting_style="none")) as out:
        done = 0
        while done < rows:
            n = min(chunk_rows, rows - done)
            idx = np.arange(done, done + n)
            tiles, pos = np.divmod(idx, tile.num_rows)
            stamps = stamp[0] + tiles * span + rel[pos]
            chunk = rest.take(pa.array(pos)).add_column(0, "stamp_ms", pa.array(stamps))
            out.write_table(chunk)
            done += n
    return path


def write_realistic_mcap(path: Path, copies: int) -> Path:
    """field-test-2.mcap's messages repeated ``copies`` times, end to end in time."""
    with MCAP_LOG.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = [(c.id, m.log_time, m.data) for _, c, m in reader.iter_messages()]
    span = summary.statistics.message_end_time - summary.statistics.message_start_time + 50_000_000
    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="bench_ingest")
        ids = {}
        for cid, ch in summary.channels.items():
            sc = summary.schemas[ch.schema_id]
            ids[cid] = w.register_channel(ch.topic, ch.message_encoding,
                                          w.register_schema(sc.name, sc.encoding, sc.data))
        for k in range(copies):
            for cid, t, data in msgs:
                w.add_message(ids[cid], log_time=t + k * span, publish_time=t + k * span,
                              data=data)
        w.finish()
    return path


def iter_json(path: Path) -> int:
    """The MCAP baseline: every message through mcap's reader and json.loads."""
    n = 0
    with path.open("rb") as f:
        for _, _, m in make_reader(f).iter_messages(log_time_order=False):
            json.loads(m.data)
            n += 1
    return n


def medians(fns: dict[str, Callable[[], object]], repeat: int
            ) -> tuple[dict[str, float], dict[str, float]]:
    """Median wall and CPU time (all threads) of each function, the runs interleaved so that
    load drifts are shared. On a shared machine CPU time is what an idle one would take."""
    wall: dict[str, list[float]] = {k: [] for k in fns}
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeat):
        for k, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            fn()
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.process_time() - c0)
    return ({k: statistics.median(v) for k, v in wall.items()},
            {k: statistics.median(v) for k, v in cpu.items()})


_PEAK = """
import sys
from pathlib import Path
{call}
hwm = next(l for l in Path("/proc/self/status").read_text().splitlines() if l.startswith("VmHWM"))
print(int(hwm.split()[1]) / 1024)
"""


def peak_mb(call: str) -> float:
    """Peak RSS (MB) of a fresh Python process running ``call``."""
    out = subprocess.run([sys.executable, "-c", _PEAK.format(call=call)], check=True,
                         capture_output=True, text=True)
    return float(out.stdout.split()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=500_000)
    ap.add_argument("--mcap-copies", type=int, default=7)
    ap.add_argument("--hours", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    print(f"load before: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} CPUs")
    csv_map, mcap_map = load_mapping(CSV_MAP), load_mapping(MCAP_MAP)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        csv_path = write_realistic_csv(tmp / "log.csv", args.rows)
        mcap_path = write_realistic_mcap(tmp / "log.mcap", args.mcap_copies)
        rows = pcsv.read_csv(csv_path).num_rows
        print(f"CSV  {rows} rows x {len(csv_map.channels) + 1} columns, "
              f"{csv_path.stat().st_size / 2**20:.0f} MB")
        t, c = medians({"pyarrow": lambda: pcsv.read_csv(csv_path),
                        "pandas": lambda: pd.read_csv(csv_path),
                        "auvlog": lambda: ingest(csv_path, csv_map)}, args.repeat)
        csv_rate, csv_ratio = rows / t["auvlog"], t["auvlog"] / t["pyarrow"]
        csv_cpu_ratio = c["auvlog"] / c["pyarrow"]
        print(f"  pyarrow.csv.read_csv  {t['pyarrow']:7.3f} s wall {c['pyarrow']:7.3f} s CPU")
        print(f"  pandas.read_csv       {t['pandas']:7.3f} s wall {c['pandas']:7.3f} s CPU")
        print(f"  auvlog ingest         {t['auvlog']:7.3f} s wall {c['auvlog']:7.3f} s CPU  "
              f"{csv_rate:10,.0f} rows/s  {csv_ratio:.2f}x pyarrow ({csv_cpu_ratio:.2f}x CPU), "
              f"{t['auvlog'] / t['pandas']:.2f}x pandas")
        msgs = iter_json(mcap_path)
        print(f"MCAP {msgs} JSON messages on 6 topics, {mcap_path.stat().st_size / 2**20:.0f} MB")
        t, c = medians({"iter_json": lambda: iter_json(mcap_path),
                        "auvlog": lambda: ingest(mcap_path, mcap_map)}, args.repeat)
        mcap_rate, mcap_ratio = msgs / t["auvlog"], t["iter_json"] / t["auvlog"]
        mcap_cpu_rate = msgs / c["auvlog"]
        print(f"  iter_messages + json  {t['iter_json']:7.3f} s wall {c['iter_json']:7.3f} s CPU  "
              f"{msgs / t['iter_json']:10,.0f} msgs/s")
        print(f"  auvlog ingest         {t['auvlog']:7.3f} s wall {c['auvlog']:7.3f} s CPU  "
              f"{mcap_rate:10,.0f} msgs/s ({mcap_ratio:.1f}x), {mcap_cpu_rate:,.0f} per CPU s")
        long_rows = round(args.hours * 3600 * 100)
        long_path = write_realistic_csv(tmp / "long.csv", long_rows, rate_hz=100.0)
        csv_path.unlink()
        mcap_path.unlink()
        print(f"memory: {args.hours:g} h at 100 Hz, {long_rows} rows, "
              f"{long_path.stat().st_size / 2**20:.0f} MB")
        ours = peak_mb(f"from auvlog.ingest import ingest_to_parquet\n"
                       f"ingest_to_parquet({str(long_path)!r}, {str(tmp / 'long.parquet')!r}, "
                       f"mapping={str(CSV_MAP)!r})")
        base = peak_mb(f"import pyarrow.csv\npyarrow.csv.read_csv({str(long_path)!r})")
        print(f"  peak RSS: ingest_to_parquet {ours:.0f} MB, pyarrow.csv.read_csv {base:.0f} MB")
    print(f"load after: {os.getloadavg()[0]:.2f}")
    print(f"RESULT csv_rows_per_s={csv_rate:.0f} csv_vs_pyarrow={csv_ratio:.2f} "
          f"mcap_msgs_per_s={mcap_rate:.0f} mcap_vs_iter_json={mcap_ratio:.2f} peak_mb={ours:.0f} "
          f"csv_cpu_vs_pyarrow={csv_cpu_ratio:.2f} mcap_msgs_per_cpu_s={mcap_cpu_rate:.0f} "
          f"pyarrow_peak_mb={base:.0f}")


if __name__ == "__main__":
    main()
