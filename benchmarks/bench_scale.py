"""Time and peak memory of ``auvlog ingest``, ``replay`` and ``report`` on a 10 h 100 Hz log.

Script, not a test: ``python benchmarks/bench_scale.py [--hours 10] [--no-smoother] [--fit]``.

The log: field test 1 (600 s, smc-dob, seeded noise) simulated at 100 Hz, written as the
vehicle-logger CSV of the sample logs (34 channels in knots, degrees, rpm, mV; a 2 s gap,
duplicated stamps, empty cells: :func:`auvlog.synth_writers.write_vehicle_logger_csv`),
then tiled end to end with a 2 s gap between copies to ``--hours`` (3.6 M rows for 10 h).
Each command runs as a subprocess of the installed CLI; its peak RSS is the ``ru_maxrss``
of that child (``os.wait4``). Replay and report run the smoother (the default, streamed by
row group as the observers are); ``--no-smoother`` passes ``--no-smoother`` to both.

Last line: ``RESULT rows= ingest_s= ingest_peak_mb= replay_s= replay_peak_mb= report_s=
report_peak_mb=`` (and ``fit_s= fit_peak_mb=`` with ``--fit``: ``auvlog fit thruster`` of
the ingested log with the file's vehicle, read decimated to 10 Hz).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv

ROOT = Path(__file__).resolve().parents[1]
GAP_MS = 2000


def write_tile(folder: Path, seed: int) -> tuple[Path, Path]:
    """600 s of field test 1 at 100 Hz as a vehicle-logger CSV and its mapping."""
    from auvlog.sim import simulate
    from auvlog.synth_writers import write_vehicle_logger_csv

    run = simulate(ROOT / "scenarios" / "field-test-1.toml", noise=True, seed=seed)
    return write_vehicle_logger_csv(run.frame, folder / "tile.csv", folder / "log.map.toml",
                                    "2021-06-14T09:30:00Z", seed=seed)


def tile_csv(tile: Path, out: Path, rows: int) -> int:
    """``tile`` repeated end to end (``GAP_MS`` between copies) to ``rows`` rows."""
    tab = pcsv.read_csv(tile, convert_options=pcsv.ConvertOptions(
        column_types={"stamp_ms": pa.int64()}))
    stamp = tab["stamp_ms"].to_numpy()
    span = int(stamp[-1] - stamp[0]) + GAP_MS
    written = 0
    with pcsv.CSVWriter(out, tab.schema,
                        write_options=pcsv.WriteOptions(quoting_style="none")) as w:
        k = 0
        while written < rows:
            part = tab.slice(0, min(tab.num_rows, rows - written))
            part = part.set_column(0, "stamp_ms", pa.array(part["stamp_ms"].to_numpy()
                                                           + np.int64(k * span)))
            w.write_table(part)
            written += part.num_rows
            k += 1
    return written


def run(args: list[str]) -> tuple[float, float]:
    """Wall time (s) and peak RSS (MB) of ``auvlog *args`` in a child process."""
    exe = shutil.which("auvlog", path=str(Path(sys.executable).parent)) or "auvlog"
    t0 = time.perf_counter()
    p = subprocess.Popen([exe, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    err = p.stderr.read().decode() if p.stderr else ""
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"auvlog {' '.join(args)} failed:\n{err}")
    return wall, usage.ru_maxrss / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=10.0, help="log length (h) at 100 Hz")
    ap.add_argument("--seed", type=int, default=8117, help="noise seed of the tile")
    ap.add_argument("--no-smoother", action="store_true", help="replay/report without it")
    ap.add_argument("--keep", type=Path, help="folder to keep the files in")
    ap.add_argument("--fit", action="store_true",
                    help="also `fit thruster` on the log (adds fit_s= fit_peak_mb=)")
    a = ap.parse_args()
    print(f"load before: {Path('/proc/loadavg').read_text().strip()}")
    with tempfile.TemporaryDirectory() as d:
        tmp = a.keep or Path(d)
        tmp.mkdir(parents=True, exist_ok=True)
        tile, mapping = write_tile(tmp, a.seed)
        rows = tile_csv(tile, tmp / "log.csv", round(a.hours * 3600 * 100))
        print(f"log: {rows} rows ({a.hours:g} h at 100 Hz), "
              f"{(tmp / 'log.csv').stat().st_size / 2**20:.0f} MB of CSV")
        sm = ["--no-smoother"] if a.no_smoother else []
        ing = run(["ingest", str(tmp / "log.csv"), "--map", str(mapping),
                   "--out", str(tmp / "log.parquet")])
        print(f"ingest  {ing[0]:7.1f} s  peak {ing[1]:6.0f} MB", flush=True)
        rep = run(["replay", str(tmp / "log.parquet"), "--vehicle",
                   str(ROOT / "vehicles" / "auv-r.toml"), "--out", str(tmp / "est.parquet"), *sm])
        print(f"replay  {rep[0]:7.1f} s  peak {rep[1]:6.0f} MB", flush=True)
        rpt = run(["report", str(tmp / "log.parquet"), "--out", str(tmp / "report.html"),
                   "--quiet", *sm])
        print(f"report  {rpt[0]:7.1f} s  peak {rpt[1]:6.0f} MB", flush=True)
        fit = run(["fit", "thruster", str(tmp / "log.parquet"), "--vehicle",
                   str(ROOT / "vehicles" / "auv-r.toml"), "--json"]) if a.fit else None
        if fit:
            print(f"fit     {fit[0]:7.1f} s  peak {fit[1]:6.0f} MB", flush=True)
    print(f"load after: {Path('/proc/loadavg').read_text().strip()}")
    print(f"RESULT rows={rows} ingest_s={ing[0]:.1f} ingest_peak_mb={ing[1]:.0f} "
          f"replay_s={rep[0]:.1f} replay_peak_mb={rep[1]:.0f} report_s={rpt[0]:.1f} "
          f"report_peak_mb={rpt[1]:.0f}" + (" smoother=off" if a.no_smoother else "")
          + (f" fit_s={fit[0]:.1f} fit_peak_mb={fit[1]:.0f}" if fit else ""))


if __name__ == "__main__":
    main()
