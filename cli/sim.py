"""``auvlog simulate``, ``auvlog itae`` and ``auvlog compare``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from auvlog.errors import ScenarioError
from auvlog_cli.common import echo_json, handle_errors

PAPER_LABELS = {
    "smc_nominal": "SMC, no uncertainty",
    "smc": "SMC with uncertainty",
    "ssc": "SSC with uncertainty",
    "smc_dob": "SMC with observer",
}
UNIT_TEXT = {
    "si": {"u": "m/s s^2", "psi": "rad s^2", "theta": "rad s^2", "z": "m s^2"},
    "deg": {"u": "m/s s^2", "psi": "deg s^2", "theta": "deg s^2", "z": "m s^2"},
}

Scenario = Annotated[Path, typer.Argument(help="Scenario TOML file (see scenarios/).")]
VehicleOpt = Annotated[
    Path | None,
    typer.Option("--vehicle", help="Vehicle TOML; default: the scenario's, else vehicles/auv-r.toml."),
]
Duration = Annotated[
    float | None, typer.Option("--duration", help="Run length in s (default: the scenario's).")
]
Deg = Annotated[bool, typer.Option("--deg", help="Angles' ITAE in deg s^2 instead of rad s^2.")]
Json = Annotated[bool, typer.Option("--json", help="Print one JSON object.")]


@handle_errors
def simulate_cmd(
    scenario: Scenario,
    out: Annotated[Path, typer.Option("--out", help="Output Parquet file (written atomically).")],
    controller: Annotated[
        str, typer.Option(help="smc (sliding mode), ssc (S-plane) or smc-dob (dual observer).")
    ] = "smc-dob",
    uncertainty: Annotated[
        bool | None,
        typer.Option("--uncertainty/--no-uncertainty",
                     help="Thruster misalignment and thrust loss in the plant (default: scenario's)."),
    ] = None,
    duration: Duration = None,
    noise: Annotated[bool, typer.Option(help="Add the scenario's seeded measurement noise.")] = False,
    seed: Annotated[int | None, typer.Option(help="Noise seed (default: the scenario's).")] = None,
    paper_law: Annotated[
        bool, typer.Option("--paper-law", help="Drop set-point derivatives as in eq. (20).")
    ] = False,
    vehicle: VehicleOpt = None,
) -> None:
    """Run one controller on a scenario and write the time series (SI, units in the file)."""
    from auvlog.controllers import CONTROLLERS
    from auvlog.sim import simulate

    if controller not in CONTROLLERS:
        raise ScenarioError(f"unknown controller {controller!r}, expected one of "
                            f"{', '.join(CONTROLLERS)}", field="--controller")
    run = simulate(scenario, controller, vehicle=vehicle, uncertainty=uncertainty,
                   duration_s=duration, noise=noise, seed=seed,
                   feedforward=False if paper_law else None)
    run.write(out)
    m = run.metadata
    typer.echo(f"{m['scenario']}: {controller}, uncertainty {'on' if m['uncertainty'] else 'off'}, "
               f"{m['duration_s']:g} s, {m['control_law']} -> {out} ({len(run.frame)} rows)")


@handle_errors
def itae_cmd(
    run: Annotated[Path, typer.Argument(help="A Parquet run or canonical log with set-points.")],
    deg: Deg = False,
    json: Json = False,
) -> None:
    """Print ITAE (eq. 54: integral of t |e| dt) of speed, yaw, pitch and depth."""
    from auvlog.metrics import itae_table
    from auvlog.table import read_table

    frame, _ = read_table(run)
    if "t" not in frame:
        raise ScenarioError("no time column 't'", path=run, field="t")
    table = itae_table(frame, degrees=deg)
    units = "deg" if deg else "si"
    duration = float(frame["t"].iloc[-1] - frame["t"].iloc[0])
    if json:
        echo_json({"duration_s": duration, "units": units, "itae": table})
        return
    typer.echo(f"ITAE over {duration:g} s")
    for k, v in table.items():
        typer.echo(f"  {k:>5}  {v:12.4g}  {UNIT_TEXT[units][k]}")


@handle_errors
def compare_cmd(
    scenario: Scenario,
    deg: Deg = False,
    json: Json = False,
    duration: Duration = None,
    vehicle: VehicleOpt = None,
) -> None:
    """The paper's comparison (Tables 3-6): SMC without uncertainty, then SMC, S-plane and
    SMC with the dual observer under uncertainty; prints ITAE of u, psi, theta, z."""
    from auvlog.compare import RUNS, compare

    result = compare(scenario, vehicle=vehicle, duration_s=duration, degrees=deg)
    if json:
        echo_json({k: result[k] for k in ("duration_s", "units", "itae")})
        return
    units = UNIT_TEXT[result["units"]]
    typer.echo(f"{result['scenario']}: ITAE (eq. 54) over {result['duration_s']:g} s, "
               f"{result['control_law']}")
    header = f"{'':24}" + "".join(f"{k:>14}" for k in ("u", "psi", "theta", "z"))
    typer.echo(header)
    typer.echo(f"{'':24}" + "".join(f"{'[' + units[k] + ']':>14}" for k in ("u", "psi", "theta", "z")))
    for name in RUNS:
        row = result["itae"][name]
        typer.echo(f"{PAPER_LABELS[name]:24}" + "".join(f"{row[k]:14.4g}" for k in row))


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate_cmd)
    app.command("itae")(itae_cmd)
    app.command("compare")(compare_cmd)
