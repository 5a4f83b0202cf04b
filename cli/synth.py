"""``auvlog synth``: make sample logs with known truth from the simulator."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from auvlog.errors import OptionError, OutputError
from auvlog.io import transaction
from auvlog.synth import make_sample_logs
from auvlog.validate import Check
from auvlog_cli.common import echo, handle_errors, note


@handle_errors
def synth_cmd(
    out_dir: Annotated[Path, typer.Argument(help="Folder for the logs (e.g. sample_logs/).")],
    seed: Annotated[int, typer.Option(help="Noise seed of the first run.")] = 2021,
    rate: Annotated[float, typer.Option("--rate", help="Logger rate of the CSV, Hz.")] = 10.0,
) -> None:
    """Simulate the paper's field tests and a bollard test on a vehicle whose thrusters differ
    from the nominal, and write them as foreign logs (CSV, MCAP, tank CSV) with their truth.
    The files are committed together at the end: an error or an interrupt writes none."""
    Check(OptionError).integer(seed, "--seed", lo=0, hi=2**63 - 2)
    Check(OptionError).number(rate, "--rate", at_least=1.0, at_most=100.0)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError("exists and is not a folder", path=out_dir, field="OUT_DIR")
    with transaction():
        files = make_sample_logs(out_dir, seed=seed, rate_hz=rate,
                                 progress=lambda m: note(f"  {m} ..."))
    for f in files:
        echo(f"wrote {f} ({Path(f).stat().st_size / 1e3:.0f} kB)")


def register(app: typer.Typer) -> None:
    app.command("synth")(synth_cmd)
