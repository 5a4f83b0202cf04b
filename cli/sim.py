"""``auvlog simulate``, ``auvlog itae`` and ``auvlog compare``."""

from __future__ import annotations

import math
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from auvlog.controllers import CONTROLLERS
from auvlog.errors import OptionError, TableError
from auvlog.io import check_outputs
from auvlog.validate import Check
from auvlog_cli.common import echo, echo_json, handle_errors
from auvlog_cli.helpfmt import Command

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

Controller = StrEnum("Controller", {name: name for name in CONTROLLERS})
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


def _check_options(duration: float | None, seed: int | None) -> None:
    opts = Check(OptionError)
    if duration is not None:
        opts.number(duration, "--duration", positive=True)
    if seed is not None:
        opts.integer(seed, "--seed", lo=0, hi=2**63 - 1)


@handle_errors
def simulate_cmd(
    scenario: Scenario,
    out: Annotated[Path, typer.Option("--out", help="Output Parquet file (written atomically).")],
    controller: Annotated[
        Controller, typer.Option(help="smc (sliding mode), ssc (S-plane) or smc-dob (dual observer).")
    ] = Controller["smc-dob"],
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
    json: Json = False,
) -> None:
    """Run one controller on a scenario and write the time series (SI, units in the file)."""
    _check_options(duration, seed)
    check_outputs({"--out": out}, (scenario, vehicle))
    from auvlog.metrics import itae_table
    from auvlog.sim import simulate

    run = simulate(scenario, controller.value, vehicle=vehicle, uncertainty=uncertainty,
                   duration_s=duration, noise=noise, seed=seed,
                   feedforward=False if paper_law else None)
    run.write(out)
    m = run.metadata
    if json:
        echo_json({"out": str(out), "rows": len(run.frame), "columns": list(run.frame.columns),
                   "simulation": m, "itae": {k: _null(v) for k, v in itae_table(run.frame).items()}})
        return
    ran = (f"{m['duration_s']:g} s" if m["lost_control_at_s"] is None else
           f"lost control at t = {m['lost_control_at_s']:g} s ({m['lost_control']})")
    echo(f"{m['scenario']}: {controller.value}, uncertainty {'on' if m['uncertainty'] else 'off'}, "
         f"{ran}, {m['control_law']} -> {out} ({len(run.frame)} rows)")


def _null(x: float | None) -> float | None:
    """JSON has no NaN: a value that is not finite becomes null."""
    return x if x is not None and math.isfinite(x) else None


@handle_errors
def itae_cmd(
    run: Annotated[Path, typer.Argument(help="A Parquet run or canonical log with set-points.")],
    deg: Deg = False,
    json: Json = False,
) -> None:
    """Print ITAE (eq. 54: integral of t |e| dt) of speed, yaw, pitch and depth.

    A channel with gaps (rows missing, or non-finite samples) has no complete ITAE: its ITAE
    over the samples it has is printed with the fraction of the time span they cover
    (``--json``: ``itae`` null, ``itae_over_finite`` and ``coverage``).
    """
    from auvlog.metrics import itae_coverage_table
    from auvlog.table import read_table

    frame, meta = read_table(run)
    if "t" not in frame or len(frame) < 2:
        raise TableError("expected a time column 't' and at least 2 rows", path=run, field="t")
    table = {k: v for k, v in itae_coverage_table(frame, degrees=deg).items() if v.coverage > 0}
    if not table:
        raise TableError("no set-point beside its channel (u_d, psi_d, theta_d or z_d with "
                         "u, psi, theta or z): nothing to score", path=run, field="u_d")
    lost = (meta.get("simulation") or {}).get("lost_control_at_s")
    units = "deg" if deg else "si"
    duration = float(frame["t"].iloc[-1] - frame["t"].iloc[0])
    if json:
        echo_json({
            "duration_s": duration, "units": units, "lost_control_at_s": lost,
            "itae": {k: _null(v.value) if v.complete and lost is None else None
                     for k, v in table.items()},
            "itae_over_finite": {k: _null(v.value) for k, v in table.items()},
            "coverage": {k: v.coverage for k, v in table.items()},
        })
        return
    echo(f"ITAE over {duration:g} s")
    if lost is not None:
        echo(f"  lost control at t = {lost:g} s: no ITAE (the run stopped there)")
        return
    for k, v in table.items():
        if v.complete:
            echo(f"  {k:>5}  {v.value:12.4g}  {UNIT_TEXT[units][k]}")
        else:  # as the report's table: the number over what was logged, and its coverage
            echo(f"  {k:>5}  {v.value:12.4g}  {UNIT_TEXT[units][k]}  over {100 * v.coverage:.1f} % "
                 "of the span only (missing or non-finite samples elsewhere)")


@handle_errors
def compare_cmd(
    scenario: Scenario,
    deg: Deg = False,
    json: Json = False,
    duration: Duration = None,
    vehicle: VehicleOpt = None,
    gain_set: Annotated[
        str | None,
        typer.Option("--gain-set", help="Gain-observer gains (eq. 43): designed or paper "
                     "(Table 2); default: the scenario's."),
    ] = None,
) -> None:
    """The paper's comparison (Tables 3-6): SMC without uncertainty, then SMC, S-plane and
    SMC with the dual observer under uncertainty; prints ITAE of u, psi, theta, z, or the
    time a run lost control."""
    from auvlog.sim.compare import GAIN_SETS, RUNS, compare

    if gain_set is not None and gain_set not in GAIN_SETS:
        raise OptionError(f"unknown gain set {gain_set!r}, expected one of "
                          f"{', '.join(GAIN_SETS)}", field="--gain-set")
    _check_options(duration, None)
    result = compare(scenario, vehicle=vehicle, duration_s=duration, degrees=deg,
                     gain_set=gain_set)
    if json:
        echo_json(result)
        return
    units = UNIT_TEXT[result["units"]]
    echo(f"{result['scenario']}: ITAE (eq. 54) over {result['duration_s']:g} s, "
               f"{result['control_law']}, gain observer: {result['gain_set']}, "
               f"saturation {'on' if result['saturation'] else 'off'}")
    header = f"{'':24}" + "".join(f"{k:>14}" for k in ("u", "psi", "theta", "z"))
    echo(header)
    echo(f"{'':24}" + "".join(f"{'[' + units[k] + ']':>14}" for k in ("u", "psi", "theta", "z")))
    for name in RUNS:
        row = result["itae"][name]
        if row is None:
            echo(f"{PAPER_LABELS[name]:24}  lost control at t = "
                       f"{result['lost_control_at_s'][name]:g} s ({result['lost_control'][name]})")
        else:
            echo(f"{PAPER_LABELS[name]:24}" + "".join(f"{row[k]:14.4g}" for k in row))


def register(app: typer.Typer) -> None:
    app.command("simulate", cls=Command)(simulate_cmd)
    app.command("itae", cls=Command)(itae_cmd)
    app.command("compare", cls=Command)(compare_cmd)
