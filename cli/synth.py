"""``auvlog synth``: make sample logs with known truth from the simulator."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from auvlog_cli.common import handle_errors


@handle_errors
def synth_cmd(
    out_dir: Annotated[Path, typer.Argument(help="Folder for the logs (e.g. sample_logs/).")],
    seed: Annotated[int, typer.Option(help="Noise seed of the first run.")] = 2021,
    rate: Annotated[float, typer.Option("--rate", help="Logger rate of the CSV, Hz.")] = 10.0,
) -> None:
    """Simulate the paper's field tests and a bollard test on a vehicle whose thrusters differ
    from the nominal, and write them as foreign logs (CSV, MCAP, tank CSV) with their truth."""
    from auvlog.synth import make_sample_logs

    files = make_sample_logs(out_dir, seed=seed, rate_hz=rate,
                             progress=lambda m: typer.echo(f"  {m} ...", err=True))
    for f in files:
        typer.echo(f"wrote {f} ({Path(f).stat().st_size / 1e3:.0f} kB)")


def register(app: typer.Typer) -> None:
    app.command("synth")(synth_cmd)
