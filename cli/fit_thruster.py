"""``auvlog fit thruster``: K_1, K_2, tau from lake logs (library: auvlog.fit.thruster)."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from auvlog.fit.thruster import DEFAULT_FIT, TORQUE_SOURCES, UNITS, ThrusterFit, fit_thruster, validate
from auvlog.io import check_outputs
from auvlog.provenance import provenance as make_provenance
from auvlog.table import read_table
from auvlog.vehicle import load_vehicle
from auvlog_cli.common import echo, echo_json, handle_errors, naming
from auvlog_cli.fit import fit_app
from auvlog_cli.helpfmt import Command

Torque = StrEnum("Torque", {name: name for name in TORQUE_SOURCES})


def _report(fit: ThrusterFit, val: dict[str, Any] | None) -> str:
    lines = []
    for i, e in sorted(fit.thrusters.items()):
        lines.append(f"thruster {i} ({e.group}):")
        for name, v in e.values.items():
            lo, hi = e.ci95[name]
            extra = ""
            if name in e.ci95_bootstrap:
                b = e.ci95_bootstrap[name]
                extra = f"  bootstrap [{b[0]:.4g}, {b[1]:.4g}]"
            held = "  HELD (not identifiable; CI of the attempt)" if name in e.held else ""
            lines.append(f"  {name:5s} = {v:.5g} {UNITS[name]}  95% CI [{lo:.4g}, {hi:.4g}]"
                         f"{extra}  (vehicle {e.vehicle_values[name]:.4g}, start {e.start[name]:.4g})"
                         f"{held}")
    if fit.shared:
        lines.append("loss scale: " + ", ".join(f"{k} = {v:.4g} {UNITS[k]}"
                                                for k, v in fit.shared.items()))
    for g in fit.groups.values():
        lines.append(f"group {g.name}: input {g.input}, condition {g.condition:.3g}, "
                     f"{g.evaluations} model evaluations")
        lines.append("  RMSE " + ", ".join(f"{k} {v:.4g}" for k, v in g.rmse.items()))
        lines.append("  correlation " + " ".join(g.params))
        for p, row in zip(g.params, g.correlation, strict=True):
            lines.append(f"    {p:9s} " + " ".join(f"{c:+.2f}" for c in row))
    for w in fit.warnings:
        lines.append(f"warning: {w.message}")
    if val:
        lines.append("validation RMSE (fitted / nominal):")
        for ch, v in val["fitted"].items():
            lines.append(f"  {ch}: {v:.4g} / {val['nominal'][ch]:.4g}")
    return "\n".join(lines)


def _read(paths: list[Path]) -> list[Any]:
    return [read_table(p)[0] for p in paths]


def thruster(
    logs: Annotated[list[Path], typer.Argument(help="Lake logs: canonical Parquet.")],
    vehicle: Annotated[Path, typer.Option(help="Nominal vehicle file (start values).")],
    validate_logs: Annotated[
        list[Path] | None, typer.Option("--validate", help="Logs to score the fit on.")
    ] = None,
    bootstrap: Annotated[int, typer.Option(help="Bootstrap refits over log segments.")] = 0,
    thruster_ids: Annotated[
        list[int] | None, typer.Option("--thruster", help="Thrusters to fit (default all).")
    ] = None,
    param: Annotated[
        list[str] | None,
        typer.Option("--param", help="Constants to fit (default: K_1 K_2 tau C_n lam0 lam1)."),
    ] = None,
    write_vehicle: Annotated[
        Path | None, typer.Option(help="Write a vehicle file with the fitted constants.")
    ] = None,
    seed: Annotated[int, typer.Option(help="Bootstrap seed.")] = 0,
    torque: Annotated[
        Torque, typer.Option(help="Source of Q_m: auto, current, Q_m, voltage, law (T_pd).")
    ] = Torque["auto"],
    json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Fit K_1, K_2, tau, C_n and the loss scale (eqs. 39, 41, 4) per thruster from logged
    torque (current, or T_pd through the vehicle file's motor law), n, u and w."""
    check_outputs({"--write-vehicle": write_vehicle}, (vehicle, *logs, *(validate_logs or ())))
    base = load_vehicle(vehicle)
    frames = _read(logs)
    with naming(" + ".join(map(str, logs))):
        fit = fit_thruster(
            frames, base, fit=tuple(param or DEFAULT_FIT),
            thrusters=tuple(thruster_ids) if thruster_ids else None, bootstrap=bootstrap,
            seed=seed, torque=torque.value,
        )
    with naming(" + ".join(map(str, validate_logs or ()))):
        val = (validate(fit, _read(validate_logs), torque=torque.value) if validate_logs
               else None)
    if json:
        out = fit.to_dict()
        out["validation"] = val or {}
        echo_json(out)
    else:
        echo(_report(fit, val))
    if write_vehicle is not None:
        from auvlog.vehicle import write_vehicle as _write

        prov = {
            **base.provenance,
            "thruster_fit": make_provenance(
                "auvlog fit thruster", logs,
                fitted=list(fit.fitted),
                not_written=[f"thruster {i}: constants unreliable (see warnings)"
                             for i in fit.unreliable],
                warnings=[w.message for w in fit.warnings],
                **{f"thruster_{i}": {k: v for k, v in e.to_dict().items() if k != "group"}
                   for i, e in fit.thrusters.items()},
            ),
        }
        _write(fit.fitted_vehicle(prov), write_vehicle)
        if not json:
            echo(f"wrote {write_vehicle}")


def register(app: typer.Typer) -> None:
    """Add ``fit thruster`` to the ``fit`` group (registered by :mod:`auvlog_cli.fit`)."""
    del app
    fit_app.command("thruster", cls=Command)(handle_errors(thruster))
