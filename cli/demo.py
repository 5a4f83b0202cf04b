"""The Quick start's end-to-end demo on the bundled sample_logs/ (``make demo``).

Runs the same commands a user would type, in order, and stops at the first failure.
"""

from __future__ import annotations

import os
import shlex
import sys
import time
from pathlib import Path

import typer

from auvlog_cli.app import app

REPO = Path(__file__).resolve().parents[1]
LOGS = REPO / "sample_logs"
OUT = REPO / "out"


def _steps() -> list[tuple[str, list[str]]]:
    v = str(REPO / "vehicles" / "auv-r.toml")
    ft1 = str(OUT / "field-test-1.parquet")
    return [
        ("ingest field test 1 (vehicle-logger CSV)",
         ["ingest", str(LOGS / "field-test-1.csv"), "--map", str(LOGS / "field-test-1.map.toml"),
          "--out", ft1]),
        ("ingest field test 2 (multi-rate MCAP)",
         ["ingest", str(LOGS / "field-test-2.mcap"), "--map", str(LOGS / "field-test-2.map.toml"),
          "--out", str(OUT / "field-test-2.parquet")]),
        ("log info", ["info", ft1]),
        ("thrust curve from the tank test",
         ["fit", "thrust-curve", str(LOGS / "tank-test.csv"),
          "--write-vehicle", str(OUT / "tank-fitted.toml"), "--vehicle", v]),
        ("thruster constants from field test 1, validated on field test 2",
         ["fit", "thruster", ft1, "--vehicle", v, "--validate", str(OUT / "field-test-2.parquet"),
          "--write-vehicle", str(OUT / "fitted.toml")]),
        ("replay the observers and the smoother",
         ["replay", ft1, "--vehicle", str(OUT / "fitted.toml"),
          "--truth", str(LOGS / "field-test-1.truth.parquet"),
          "--out", str(OUT / "field-test-1-est.parquet")]),
        ("rerun the paper's comparison (eq. 53, 600 s)",
         ["compare", str(REPO / "scenarios" / "paper-eq53.toml"), "--deg"]),
        ("post-mission report",
         ["report", ft1, "--vehicle", str(OUT / "fitted.toml"), "--tank", str(LOGS / "tank-test.csv"),
          "--out", str(OUT / "report.html")]),
    ]


def _shown(arg: str) -> str:
    """A path as the user can copy it: relative to the working directory when under it."""
    if "/" not in arg:
        return arg
    rel = os.path.relpath(arg)
    return arg if rel.startswith("..") else rel


def main() -> None:
    OUT.mkdir(exist_ok=True)
    t0 = time.perf_counter()
    for title, args in _steps():
        typer.echo(f"\n== {title}\n$ auvlog {shlex.join(_shown(a) for a in args)}")
        try:
            app(args, standalone_mode=False)
        except typer.Exit as stop:
            if stop.exit_code:
                sys.exit(stop.exit_code)
    typer.echo(f"\ndemo finished in {time.perf_counter() - t0:.0f} s; report: {OUT / 'report.html'}")


if __name__ == "__main__":
    main()
