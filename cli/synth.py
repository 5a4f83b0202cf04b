"""``auvlog synth``: make sample logs with known truth from the simulator."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from auvlog_cli.common import echo_json, handle_errors
from auvlog_cli.helpfmt import Command


@handle_errors
def synth_cmd(
    out_dir: Annotated[Path, typer.Argument(help="Folder for the logs (e.g. sample_logs/).")],
    seed: Annotated[int, typer.Option(help="Noise seed of the first run (with --draws: the "
                                           "first draw's seed).")] = 2021,
    rate: Annotated[float, typer.Option("--rate", help="Logger rate of the CSV, Hz.")] = 10.0,
    draws: Annotated[int, typer.Option("--draws", min=0, help=(
        "Instead of the sample logs, write this many robustness-harness draws (a vehicle, ESC, "
        "logger and mission each, docs/harness.md) into OUT_DIR/draw-SEED/."))] = 0,
    tank: Annotated[bool, typer.Option("--tank/--no-tank", help=(
        "With --draws: also write a tank (bollard) series of each draw's thrusters."))] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object: the files "
                                          "written (and the draws).")] = False,
) -> None:
    """Simulate the paper's field tests and a bollard test on a vehicle whose thrusters differ
    from the nominal, and write them as foreign logs (CSV, MCAP, tank CSV) with their truth;
    or, with --draws, fresh draws of the robustness harness."""
    say = lambda m: typer.echo(f"  {m} ...", err=True)  # noqa: E731
    runs: list[dict[str, Any]] = []
    files: list[Path] = []
    if draws:
        from auvlog.harness import draw, run_draw

        for s in range(seed, seed + draws):
            say(f"draw {s}")
            folder = Path(out_dir) / f"draw-{s}"
            log = run_draw(draw(s), folder, tank=tank)
            d = log.draw
            files += log.files.values()
            runs.append({"seed": s, "dir": str(folder), "format": d.logger.format,
                         "rate_hz": d.logger.rate_hz, "mission": d.mission.description,
                         "redrawn": d.attempt})
            if not as_json:
                typer.echo(f"wrote {folder}: {d.logger.format} at {d.logger.rate_hz:g} Hz, "
                           f"{d.mission.description}"
                           + (f" (redrawn {d.attempt}x: lost control)" if d.attempt else ""))
    else:
        from auvlog.synth import make_sample_logs

        files = make_sample_logs(out_dir, seed=seed, rate_hz=rate, progress=say)
        if not as_json:
            for f in files:
                typer.echo(f"wrote {f} ({f.stat().st_size / 1e3:.0f} kB)")
    if as_json:
        echo_json({"out_dir": str(out_dir), "seed": seed, "draws": runs,
                   "files": [{"path": str(f), "bytes": f.stat().st_size} for f in files]})


def register(app: typer.Typer) -> None:
    app.command("synth", cls=Command)(synth_cmd)
