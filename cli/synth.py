"""``auvlog synth``: make sample logs with known truth from the simulator."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Annotated, Any

import typer

from auvlog.errors import OptionError, OutputError
from auvlog.io import transaction
from auvlog.validate import Check
from auvlog_cli.common import echo, echo_json, handle_errors, note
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
    or, with --draws, fresh draws of the robustness harness. The sample set is committed
    together at the end, each draw folder as a whole: an error or an interrupt writes none."""
    Check(OptionError).integer(seed, "--seed", lo=0, hi=2**63 - 2 - draws)
    Check(OptionError).number(rate, "--rate", at_least=1.0, at_most=100.0)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError("exists and is not a folder", path=out_dir, field="OUT_DIR")
    runs: list[dict[str, Any]] = []
    if draws:
        files = _write_draws(out_dir, seed, draws, tank, runs, quiet=as_json)
    else:
        from auvlog.synth import make_sample_logs

        with transaction():
            files = make_sample_logs(out_dir, seed=seed, rate_hz=rate,
                                     progress=lambda m: note(f"  {m} ..."))
        if not as_json:
            for f in files:
                echo(f"wrote {f} ({Path(f).stat().st_size / 1e3:.0f} kB)")
    if as_json:
        echo_json({"out_dir": str(out_dir), "seed": seed, "draws": runs,
                   "files": [{"path": str(f), "bytes": Path(f).stat().st_size} for f in files]})


def _write_draws(out_dir: Path, seed: int, draws: int, tank: bool, runs: list[dict[str, Any]],
                 quiet: bool) -> list[Path]:
    """Each draw is written and ingested in a temporary folder, then renamed into place."""
    from auvlog.harness import draw, run_draw

    files: list[Path] = []
    for s in range(seed, seed + draws):
        final = out_dir / f"draw-{s}"
        if final.exists():
            raise OutputError("exists: remove it or choose another --seed", path=final,
                              field="OUT_DIR")
        note(f"  draw {s} ...")
        out_dir.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".draw-{s}.", dir=out_dir))
        try:
            log = run_draw(draw(s), tmp, tank=tank)
            tmp.rename(final)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        d = log.draw
        files += [final / f.name for f in log.files.values()]
        runs.append({"seed": s, "dir": str(final), "format": d.logger.format,
                     "rate_hz": d.logger.rate_hz, "mission": d.mission.description,
                     "redrawn": d.attempt})
        if not quiet:
            echo(f"wrote {final}: {d.logger.format} at {d.logger.rate_hz:g} Hz, "
                 f"{d.mission.description}"
                 + (f" (redrawn {d.attempt}x: lost control)" if d.attempt else ""))
    return files


def register(app: typer.Typer) -> None:
    app.command("synth", cls=Command)(synth_cmd)
