"""``auvlog fit thruster``: C_n, tau, loss scale, K_1, K_n from lake logs (auvlog.fit.thruster)."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from auvlog.errors import FitError
from auvlog.fit.priors import DEFAULT_FIT, Priors
from auvlog.fit.torque import SOURCES as TORQUE_SOURCES
from auvlog.io import check_outputs
from auvlog.provenance import provenance as make_provenance
from auvlog.vehicle import load_vehicle
from auvlog_cli.common import echo, echo_json, handle_errors, naming
from auvlog_cli.fit import JsonOption, ThrustersOption, fit_app, write_option
from auvlog_cli.helpfmt import Command

if TYPE_CHECKING:
    from auvlog.fit.thruster import Constant, ThrusterFit

Torque = StrEnum("Torque", {name: name for name in TORQUE_SOURCES})


def _line(name: str, c: Constant) -> str:
    from auvlog.fit.thruster import UNITS

    tag = "" if c.identified else f"  NOT IDENTIFIED ({c.note or 'prior interval'}; kept)"
    held = f", {100 * c.held_share:.0f}% of the variance from held constants" if (
        c.identified and c.held_share > 0.05) else ""
    return (f"  {name:6s} = {c.value:.5g} {UNITS.get(name, '')}  95% CI [{c.ci95[0]:.4g}, "
            f"{c.ci95[1]:.4g}]  (vehicle {c.prior:.4g}{held}){tag}")


def _report(fit: ThrusterFit, val: dict[str, Any] | None) -> str:
    lines = []
    for i, e in sorted(fit.thrusters.items()):
        lines.append(f"thruster {i} ({e.group}; torque: {e.torque or 'not used'}):")
        lines += [_line(k, c) for k, c in e.constants.items()]
    if fit.shared:
        lines.append("loss scale lam(u) = lam0 + lam1 |u|:")
        lines += [_line(k, c) for k, c in fit.shared.items()]
    for g in fit.groups.values():
        lines.append(f"{g.name}: {g.evaluations} model evaluations, condition {g.condition:.3g}, "
                     "RMSE " + ", ".join(f"{k} {v:.4g}" for k, v in g.rmse.items()))
    lines += [f"warning: {w.message}" for w in fit.warnings]
    if val:
        lines.append(f"validation (one-step RMSE, fitted / input vehicle; score {val['score']:.3f}, "
                     f"{'worse' if val['worse'] else 'better or equal'}):")
        lines += [f"  {ch}: {v:.4g} / {val['nominal'][ch]:.4g}" for ch, v in val["fitted"].items()]
    return "\n".join(lines)


def _priors(items: list[str] | None) -> Priors:
    out: dict[str, float] = {}
    for it in items or []:
        name, sep, value = it.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise FitError(f"--prior expects NAME=NUMBER, got {it!r}", field="prior") from None
        if not sep:
            raise FitError(f"--prior expects NAME=NUMBER, got {it!r}", field="prior")
    return Priors().with_overrides(out)


def thruster(
    logs: Annotated[list[Path], typer.Argument(help="Lake logs: canonical Parquet.")],
    vehicle: Annotated[Path, typer.Option(help="The vehicle file the ESC and controller ran.")],
    tank: Annotated[
        Path | None, typer.Option(help="A tank time series with V and I: K_1, K_n from its "
                                       "steady holds, tau from their loss transients, joined "
                                       "to the lake's (docs/fit.md).")
    ] = None,
    tank_map: Annotated[Path | None, typer.Option(help="TOML mapping of the --tank file.")] = None,
    validate_logs: Annotated[
        list[Path] | None, typer.Option("--validate", help="Other logs to score the fit on.")
    ] = None,
    thruster_ids: ThrustersOption = None,
    param: Annotated[
        list[str] | None,
        typer.Option("--param", help=f"Constants to fit (default: {' '.join(DEFAULT_FIT)}; "
                                     "also J_m, K_2)."),
    ] = None,
    prior: Annotated[
        list[str] | None,
        typer.Option("--prior", help="Prior sd of the vehicle file's constants, NAME=VALUE "
                                     "(e.g. K_2_rel=0.5, gamma_rad=0.05; docs/fit.md)."),
    ] = None,
    torque: Annotated[
        Torque, typer.Option(help=f"Source of Q_m: {', '.join(TORQUE_SOURCES)}.")
    ] = Torque["auto"],
    write_vehicle: Annotated[Path | None, write_option("the identified constants")] = None,
    force: Annotated[
        bool, typer.Option(help="Write even when the fit validates worse than the input vehicle.")
    ] = False,
    json: JsonOption = False,
) -> None:
    """Fit C_n, tau, lam0, lam1 (eqs. 4, 9, 38, 39) and K_1, K_n (eq. 41) per thruster; a
    constant the logs cannot determine keeps the vehicle file's value and is not written."""
    from auvlog.fit.thruster import FIT_RATE_HZ, fit_thruster, read_log, validate

    check_outputs({"--write-vehicle": write_vehicle},
                  (vehicle, *logs, *(validate_logs or ()), *(p for p in (tank, tank_map) if p)))
    base = load_vehicle(vehicle)
    priors = _priors(prior)
    shafts = None
    if tank is not None:
        from auvlog.fit.tank import load_tank
        from auvlog.fit.tank_shaft import tank_shaft

        shafts = tank_shaft(load_tank(tank, mapping=tank_map), base, priors, source=str(tank))
    read = [read_log(p) for p in logs]
    frames = [fr for fr, _ in read]
    others = [read_log(p)[0] for p in validate_logs or []]
    decimated = {str(p): m for p, (_, m) in zip(logs, read, strict=True) if m > 1}
    with naming(" + ".join(map(str, logs))):
        fit = fit_thruster(frames, base, fit=tuple(param or DEFAULT_FIT),
                           thrusters=tuple(thruster_ids) if thruster_ids else None,
                           torque=torque.value, priors=priors, tank=shafts)
    with naming(" + ".join(map(str, validate_logs or ()))):
        val = validate(fit, others) if others else None
    new_vehicle = None
    if write_vehicle is not None:
        identified = [k for k, c in fit.constants().items() if c.identified]
        if not identified:
            raise FitError("no constant is identified by these logs: nothing to write",
                           path=logs[0], field="write-vehicle")
        if val is not None and val["worse"] and not force:
            raise FitError(f"the fit predicts the validation logs worse than the input vehicle "
                           f"(score {val['score']:.3f} > 1): not written (--force to write)",
                           path=validate_logs[0] if validate_logs else None,
                           field="write-vehicle")
        prov = {
            **base.provenance,
            "thruster_fit": make_provenance(
                "auvlog fit thruster", logs,
                fitted=list(fit.fitted), written=identified,
                tank=str(tank) if tank else "none",
                validation=("not validated" if val is None else
                            {"logs": [str(p) for p in validate_logs or []],
                             "score": val["score"], "forced": bool(val["worse"] and force)}),
                warnings=[w.message for w in fit.warnings],
                **{f"thruster_{i}": {k: c.to_dict() for k, c in e.constants.items()}
                   for i, e in fit.thrusters.items()},
            ),
        }
        new_vehicle = fit.fitted_vehicle(prov)
    if json:
        echo_json({**fit.to_dict(), "validation": val or {}, "decimation": decimated})
    else:
        for p, m in decimated.items():
            echo(f"note: {p}: every {m}th row read (the fit works at <= {FIT_RATE_HZ:g} Hz)")
        echo(_report(fit, val))
    if new_vehicle is not None and write_vehicle is not None:
        from auvlog.vehicle import write_vehicle as _write

        _write(new_vehicle, write_vehicle)
        if not json:
            note = "" if val is not None else " (not validated: pass --validate OTHER.parquet)"
            echo(f"wrote {write_vehicle}{note}")


def register(app: typer.Typer) -> None:
    """Add ``fit thruster`` to the ``fit`` group (registered by :mod:`auvlog_cli.fit`)."""
    del app
    fit_app.command("thruster", cls=Command)(handle_errors(thruster))
