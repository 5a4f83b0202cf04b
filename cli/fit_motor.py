"""``auvlog fit motor``: the DC-motor map V = R_a I + K_e 2 pi n (library: auvlog.fit.motor)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from auvlog.errors import FitError, MappingError
from auvlog.io import check_outputs
from auvlog.provenance import provenance as make_provenance
from auvlog.schema import N_THRUSTERS
from auvlog_cli.common import echo, echo_json, handle_errors
from auvlog_cli.fit import (
    BaseVehicleOption,
    JsonOption,
    MapOption,
    ThrustersOption,
    fit_app,
    write_option,
)
from auvlog_cli.helpfmt import Command

if TYPE_CHECKING:
    from auvlog.fit.motor import MotorFit


def _fits(source: Path, mapping: Path | None, method: str, thrusters: list[int] | None
          ) -> dict[int | str, MotorFit]:
    """A canonical log (channels V_i, I_i, n_i) or a tank test (thruster, n, V, I)."""
    from auvlog.fit.motor import fit_motor, fit_motor_tank
    from auvlog.fit.tank import load_tank
    from auvlog.table import read_table

    if source.suffix.lower() in (".parquet", ".pq"):
        frame, _ = read_table(source)
        if "V_1" in frame.columns or "I_1" in frame.columns or "n_1" in frame.columns:
            ids = thrusters or [i for i in range(1, N_THRUSTERS + 1)
                                if all(f"{c}_{i}" in frame.columns for c in ("V", "I", "n"))]
            if not ids:
                raise FitError("the log has no thruster with V_i, I_i and n_i", path=source,
                               field="V_1")
            return {i: fit_motor([frame], i, method=method) for i in ids}
    data = load_tank(source, mapping=mapping)
    fits = fit_motor_tank(data, method=method, source=str(source))
    if thrusters:
        fits = {k: f for k, f in fits.items() if str(k) in {str(i) for i in thrusters}}
        if not fits:
            raise FitError(f"no thruster {thrusters} in the tank file", path=source,
                           field="thruster")
    return fits


def _report(fits: dict[int | str, MotorFit]) -> str:
    lines = []
    for k, f in fits.items():
        lines.append(f"thruster {k}: R_a = {f.R_a:.5g} ohm  95% CI [{f.R_a_ci95[0]:.4g}, "
                     f"{f.R_a_ci95[1]:.4g}];  K_e = {f.K_e:.5g} V s/rad  95% CI "
                     f"[{f.K_e_ci95[0]:.4g}, {f.K_e_ci95[1]:.4g}];  RMSE {f.rmse_V:.3g} V, "
                     f"{f.n_points} points ({f.method})")
    lines.append(f"note: {next(iter(fits.values())).note}")
    return "\n".join(lines)


def motor(
    source: Annotated[Path, typer.Argument(help="Tank test (CSV/Parquet with thruster, n, V, "
                                                "I) or a canonical log with V_i, I_i, n_i.")],
    map_: MapOption = None,
    thruster_ids: ThrustersOption = None,
    method: Annotated[str, typer.Option(help="iv (instrumental variables) or ls.")] = "iv",
    vehicle: BaseVehicleOption = None,
    write_vehicle: Annotated[Path | None, write_option("the fitted [motor] map")] = None,
    json: JsonOption = False,
) -> None:
    """Fit R_a and K_e (K_t = K_e) per thruster, with 95 % intervals, from V, I and n."""
    from auvlog.vehicle import load_vehicle

    check_outputs({"--write-vehicle": write_vehicle}, (source, map_, vehicle))
    if method not in ("iv", "ls"):
        raise MappingError(f"unknown method {method!r} (iv, ls)", field="method")
    fits = _fits(source, map_, method, thruster_ids)
    new: Any = None
    if write_vehicle is not None:
        base = load_vehicle(vehicle)
        R_a, K_e = list(base.motor.R_a_ohm), list(base.motor.K_e_Vs_rad)
        for k, f in fits.items():
            s = str(k)
            if not (s.isdigit() and 1 <= int(s) <= N_THRUSTERS):
                raise MappingError(f"thruster id {k!r} is not one of 1..{N_THRUSTERS}: cannot "
                                   "write it to a vehicle file", path=source, field="thruster")
            R_a[int(s) - 1], K_e[int(s) - 1] = f.R_a, f.K_e
        new = base.with_values(
            motor={"R_a_ohm": tuple(R_a), "K_e_Vs_rad": tuple(K_e)},
            provenance={"motor_map": make_provenance(
                "auvlog fit motor", [source], note="K_t = K_e assumed",
                **{f"thruster_{k}": f.to_dict() for k, f in fits.items()})})
    if json:
        echo_json({"thrusters": {str(k): f.to_dict() for k, f in fits.items()}})
    else:
        echo(_report(fits))
    if new is not None and write_vehicle is not None:
        from auvlog.vehicle import write_vehicle as _write

        _write(new, write_vehicle)
        if not json:
            echo(f"wrote {write_vehicle} ([motor] R_a_ohm, K_e_Vs_rad)")


def register(app: typer.Typer) -> None:
    """Add ``fit motor`` to the ``fit`` group."""
    del app
    fit_app.command("motor", cls=Command)(handle_errors(motor))
