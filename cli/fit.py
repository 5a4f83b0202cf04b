"""``auvlog fit``: identify thruster constants. ``fit thrust-curve`` fits eq. (38) to tank data."""

from __future__ import annotations

import math
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from auvlog.errors import MappingError
from auvlog.io import atomic_path, check_outputs, transaction
from auvlog.provenance import provenance as make_provenance
from auvlog.schema import N_THRUSTERS
from auvlog_cli.common import echo, echo_json, handle_errors
from auvlog_cli.helpfmt import Command, Group

if TYPE_CHECKING:
    from auvlog.fit.thrust_curve import ThrustCurveFit

fit_app = typer.Typer(
    cls=Group, help="Identify thruster constants from tank tests and lake logs.", no_args_is_help=True
)


# options shared by the fit commands (fit_motor, fit_thruster)
MapOption = Annotated[Path | None, typer.Option(
    "--map", help="TOML tank mapping (columns, units).")]
ThrustersOption = Annotated[list[int] | None, typer.Option(
    "--thruster", help="Thrusters to fit (default all).")]
BaseVehicleOption = Annotated[Path | None, typer.Option(
    "--vehicle", help="Base vehicle for --write-vehicle (default: bundled AUV-R).")]
JsonOption = Annotated[bool, typer.Option("--json", help="Print JSON.")]


def write_option(what: str) -> Any:
    """``--write-vehicle``: write a vehicle file with ``what``."""
    return typer.Option("--write-vehicle", help=f"Write a vehicle file with {what}.")


class Preset(StrEnum):
    t200 = "t200"


class Criterion(StrEnum):
    aicc = "aicc"
    bic = "bic"


def register(app: typer.Typer) -> None:
    """Add the ``fit`` group (with ``fit motor``) to the main application."""
    from auvlog_cli import fit_motor

    fit_motor.register(app)
    app.add_typer(fit_app, name="fit")


def _ci(ci: tuple[float, float] | None) -> str:
    return "" if ci is None else f"[{ci[0]:.6g}, {ci[1]:.6g}]"


def _report(fits: dict[int | str, ThrustCurveFit]) -> str:
    lines = []
    for tid, f in fits.items():
        settled = ("settling unknown: tau not identified" if f.n_unsettled is None
                   else f"{f.n_unsettled} unsettled")
        held = f", {f.n_holds} holds ({settled})" if f.n_holds else ""
        lines.append(
            f"thruster {tid}: model {f.model} (eq. 38), {f.n_points} points{held}, "
            f"{f.n_excluded} excluded, R^2 {f.r2:.5f}, RMSE {f.rmse:.4g} N"
        )
        lines.append(f"  C_n     = {f.C_n:.6g} N/(rev/s)^2  95% CI {_ci(f.C_n_ci95)}")
        if f.C_n_fwd is not None:
            # r2_fwd/rev: the headline model's R^2 over each direction's rows (not a fit of
            # that direction alone)
            lines.append(
                f"  C_n_fwd = {f.C_n_fwd:.6g}  95% CI {_ci(f.C_n_fwd_ci95)}  "
                f"({f.model} model's R^2 on forward rows {f.r2_fwd:.5f})"
            )
            lines.append(
                f"  C_n_rev = {f.C_n_rev:.6g}  95% CI {_ci(f.C_n_rev_ci95)}  "
                f"({f.model} model's R^2 on reverse rows {f.r2_rev:.5f})"
            )
        if f.dead_zone is not None:
            lines.append(
                f"  extra model {f.dead_zone_model}: n0 = {f.dead_zone:.4g} rev/s  95% CI "
                f"{_ci(f.dead_zone_ci95)}, coefficient of (|n| - n0)^2 {f.dead_zone_C_n:.6g} "
                "(not the headline)"
            )
        ranked = sorted(f.aic.items(), key=lambda kv: kv[1])
        lines.append(
            f"  {f.criterion.upper()} (information; prefers {f.preferred}): "
            + ", ".join(f"{name} {val:.1f}" for name, val in ranked)
        )
    return "\n".join(lines)


def _thruster_index(tid: int | str) -> int | None:
    s = str(tid).strip()
    if s.isdigit() and 1 <= int(s) <= N_THRUSTERS:
        return int(s) - 1
    return None


def _vehicle_update(
    fits: dict[int | str, ThrustCurveFit],
    base: Path | None,
    sources: list[Path],
    all_thrusters: bool,
    tank: Path,
) -> Any:
    """The vehicle with fitted C_n (eq. 38 values) and provenance; raises before any write."""
    from auvlog.vehicle import load_vehicle

    if all_thrusters:
        if len(fits) != 1:
            raise MappingError(
                f"--all-thrusters needs a tank file with one thruster, got {len(fits)} "
                f"({', '.join(map(str, fits))})",
                path=tank,
                field="thruster",
            )
        (only,) = fits.values()
        targets = {i: only for i in range(N_THRUSTERS)}
    else:
        targets = {}
        for tid, f in fits.items():
            idx = _thruster_index(tid)
            if idx is None:
                hint = " (or --all-thrusters for a single-thruster file)" if len(fits) == 1 else ""
                raise MappingError(
                    f"thruster id {tid!r} is not one of 1..{N_THRUSTERS}: cannot write it to a "
                    f"vehicle file; rename the ids{hint}",
                    path=tank,
                    field="thruster",
                )
            targets[idx] = f
    vehicle = load_vehicle(base)
    C_n = list(vehicle.thrusters.C_n)
    entries: dict[str, Any] = {}
    for idx, f in sorted(targets.items()):
        C_n[idx] = f.C_n_eq38
        entry: dict[str, Any] = {
            "fit_id": str(f.thruster),
            "model": f.model,
            "C_n": f.C_n_eq38,
            "C_n_ci95": list(f.C_n_eq38_ci95),
            "n_points": f.n_points,
            "n_excluded": f.n_excluded,
        }
        for key, value in f.to_dict(full=True).items():
            if key.startswith(("C_n_fwd", "C_n_rev", "extra_model", "n_holds")) or key == "r2":
                entry[key] = value
        entries[f"thruster_{idx + 1}"] = {
            k: v for k, v in entry.items() if not (isinstance(v, float) and math.isnan(v))
        }
    provenance = {
        "thrust_curve": make_provenance(
            "auvlog fit thrust-curve", sources,
            note="C_n is the eq. (38) fit (one coefficient, no dead zone)",
            **entries,
        )
    }
    return vehicle.with_values(thrusters={"C_n": tuple(C_n)}, provenance=provenance)


@fit_app.command("thrust-curve", cls=Command)
@handle_errors
def thrust_curve(
    tank: Annotated[
        Path,
        typer.Argument(
            help="Tank test: CSV or canonical Parquet (a folder of "
            "T200-Thrusters-<V>V.csv with --preset t200)."
        ),
    ],
    map_: MapOption = None,
    preset: Annotated[
        Preset | None, typer.Option(help="Built-in layout: t200 = Blue Robotics T200 tables.")
    ] = None,
    id_col: Annotated[str | None, typer.Option(help="Thruster id column.")] = None,
    rpm_col: Annotated[str | None, typer.Option(help="Shaft speed column.")] = None,
    thrust_col: Annotated[str | None, typer.Option(help="Thrust column.")] = None,
    speed_unit: Annotated[
        str | None,
        typer.Option(
            help="Unit of the speed column (default: Parquet metadata, else rev/s for a "
            "column named n, else rpm)."
        ),
    ] = None,
    thrust_unit: Annotated[
        str | None,
        typer.Option(help="Unit of the thrust column (default N, or the Parquet metadata)."),
    ] = None,
    asymmetric: Annotated[
        bool,
        typer.Option(
            "--asymmetric/--symmetric",
            help="Headline: eq. 38 per direction, or one C_n (default).",
        ),
    ] = False,
    dead_zone: Annotated[
        bool,
        typer.Option(
            "--dead-zone/--no-dead-zone",
            help="Also report the labelled extra dead-zone model (never the headline).",
        ),
    ] = True,
    criterion: Annotated[Criterion, typer.Option(help="Information criterion.")] = Criterion.aicc,
    plot: Annotated[Path | None, typer.Option(help="Write the data/fit/residual figure.")] = None,
    write_vehicle: Annotated[Path | None, write_option("the fitted C_n")] = None,
    vehicle: BaseVehicleOption = None,
    all_thrusters: Annotated[
        bool, typer.Option(help="Apply a single-thruster fit to all 4 thrusters.")
    ] = False,
    json: JsonOption = False,
) -> None:
    """Fit F = C_n n|n| (eq. 38, n in rev/s) per thruster by weighted least squares."""
    from auvlog.fit.tank import load_t200, load_tank
    from auvlog.fit.thrust_curve import fit_thrust_curve, fits_to_json

    check_outputs({"--plot": plot, "--write-vehicle": write_vehicle}, (tank, map_, vehicle))
    if preset is Preset.t200:
        if map_ or id_col or rpm_col or thrust_col or speed_unit or thrust_unit:
            raise MappingError(
                "--preset t200 fixes the columns and units; drop the mapping options",
                path=tank,
                field="preset",
            )
        data = load_t200(tank)
        sources = [Path(p) for p in data.attrs["sources"]]
    else:
        data = load_tank(
            tank,
            id_col=id_col,
            rpm_col=rpm_col,
            thrust_col=thrust_col,
            mapping=map_,
            speed_unit=speed_unit,
            thrust_unit=thrust_unit,
        )
        sources = [tank]
    fits = fit_thrust_curve(
        data,
        asymmetric=asymmetric,
        dead_zone=dead_zone,
        criterion=criterion.value,
        source=str(tank),
    )
    # Everything that can fail is done before anything is written.
    new_vehicle = None
    if write_vehicle is not None:
        new_vehicle = _vehicle_update(fits, vehicle, sources, all_thrusters, tank)
    fig = None
    if plot is not None:
        from auvlog.report.thrust_curve_plot import plot_thrust_curve

        fig = plot_thrust_curve(fits, title=tank.name)
        fmt = plot.suffix.lstrip(".").lower()
        if fmt not in fig.canvas.get_supported_filetypes():
            raise MappingError(
                f"unsupported figure format {fmt!r} (use .png, .pdf or .svg)",
                path=plot,
                field="plot",
            )

    reason = data.attrs.get("excluded_reason")
    if json:
        if reason:
            echo(f"excluded: {reason}", err=True)
        echo_json(fits_to_json(fits))
    else:
        if reason:
            echo(f"excluded: {reason}")
        echo(_report(fits))
    from auvlog.vehicle import write_vehicle as _write

    with transaction():  # the figure and the vehicle, both or neither
        if fig is not None and plot is not None:
            with atomic_path(plot) as tmp:
                fig.savefig(tmp, format=plot.suffix.lstrip(".").lower(), dpi=120)
        if new_vehicle is not None and write_vehicle is not None:
            _write(new_vehicle, write_vehicle)
    if not json and fig is not None:
        echo(f"wrote {plot}")
    if not json and new_vehicle is not None:
        echo(f"wrote {write_vehicle} (C_n from the eq. 38 fit)")
