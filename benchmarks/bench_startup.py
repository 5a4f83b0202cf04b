"""Start-up time of the CLI, beside the bare interpreter's in the same run.

    python benchmarks/bench_startup.py [--repeat 7]

help: ``auvlog --help``; every ``auvlog CMD --help`` (the moment a command's own work
would start: its arguments are parsed, its module imported). cold simulate: ``auvlog
simulate`` of 20 s of scenarios/paper-eq53.toml with an empty ``NUMBA_CACHE_DIR`` (every
kernel it needs compiled), the time until the CLI's "compiling" line appears, then the same
run with the cache warm. first simulate: the same run in another empty cache after the
install step ``auvlog.precompile.compile_kernels`` (what ``make install`` runs; its time is
``install_compile_s``), i.e. the first simulate of a new install. Each process is started
as the console script does (``python -m auvlog_cli.app``) from an empty folder; times are
medians of wall clock and of CPU (user + sys: what an idle machine would take).

Ends with ``RESULT help_s= first_simulate_s=`` and the other figures.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "paper-eq53.toml"
COMMANDS = ["ingest", "info", "export", "replay", "fit", "fit thrust-curve", "fit thruster",
            "simulate", "itae", "compare", "report", "synth"]


def run(args: list[str], cwd: Path, env: dict[str, str] | None = None) -> tuple[float, float]:
    """(wall s, CPU s) of one process; it must succeed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(args, cwd=cwd, env=env, check=True, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime


def median_run(args: list[str], cwd: Path, repeat: int) -> tuple[float, float]:
    walls, cpus = zip(*(run(args, cwd) for _ in range(repeat)), strict=True)
    return statistics.median(walls), statistics.median(cpus)


def first_line_s(args: list[str], cwd: Path, env: dict[str, str]) -> tuple[float, float, str]:
    """(s until the first stderr line, s until exit, that line) of one process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(args, cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stderr.readline() if proc.stderr else ""
    first = time.perf_counter() - t0
    proc.communicate()
    if proc.returncode:
        raise SystemExit(f"{' '.join(args)} failed")
    return first, time.perf_counter() - t0, line.strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    auvlog = [sys.executable, "-m", "auvlog_cli.app"]
    print(f"load before: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        py_wall, py_cpu = median_run([sys.executable, "-c", "pass"], tmp, args.repeat)
        help_wall, help_cpu = median_run([*auvlog, "--help"], tmp, args.repeat)
        print(f"python -c pass        {py_wall:6.3f} s wall  {py_cpu:6.3f} s CPU")
        print(f"auvlog --help         {help_wall:6.3f} s wall  {help_cpu:6.3f} s CPU")
        worst = (0.0, 0.0, "")
        for cmd in COMMANDS:
            wall, cpu = median_run([*auvlog, *cmd.split(), "--help"], tmp, max(3, args.repeat // 2))
            print(f"auvlog {cmd + ' --help':<22} {wall:6.3f} s wall  {cpu:6.3f} s CPU")
            worst = max(worst, (wall, cpu, cmd))
        sim = [*auvlog, "simulate", str(SCENARIO), "--duration", "20", "--out",
               str(tmp / "run.parquet")]
        env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp / "numba-cache")}
        notice, cold, line = first_line_s(sim, tmp, env)
        _, warm, _ = first_line_s(sim, tmp, env)
        print(f"cold simulate (empty cache) {cold:6.2f} s; first stderr line after "
              f"{notice:.2f} s: {line!r}")
        print(f"second simulate (warm)      {warm:6.2f} s")
        env["NUMBA_CACHE_DIR"] = str(tmp / "install-cache")
        code = "from auvlog.precompile import compile_kernels; compile_kernels()"
        install, _ = run([sys.executable, "-c", code], tmp, env)
        _, first, line = first_line_s(sim, tmp, env)
        print(f"install step compile_kernels {install:6.2f} s; then the first simulate "
              f"{first:6.2f} s (stderr: {line!r})")
    print(f"load after: {os.getloadavg()[0]:.2f}")
    print(f"RESULT help_s={help_wall:.3f} first_simulate_s={first:.2f} cold_simulate_s={cold:.2f} "
          f"install_compile_s={install:.1f} help_cpu_s={help_cpu:.3f} "
          f"cmd_help_max_s={worst[0]:.3f} cmd_help_max_cpu_s={worst[1]:.3f} "
          f"compile_notice_s={notice:.2f} warm_simulate_s={warm:.2f} python_s={py_wall:.3f}")


if __name__ == "__main__":
    main()
