"""Vehicle files: TOML -> frozen, validated dataclasses (the one source of truth).

A vehicle file holds the rigid-body and hydrodynamic coefficients (Table 1), the thruster
geometry behind H (eq. 6) and E_1..E_8 (eq. 8), per-thruster constants (Table 2), motor and
loss-truth models, misalignment and the controller and observer gains. Every value is SI.
A missing key, a wrong type, a non-finite or non-physical value raises
:class:`~auvlog.errors.VehicleFileError` naming the file and the key.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomlkit

from auvlog.errors import VehicleFileError
from auvlog.io import atomic_write_text, read_toml, toml_dumps
from auvlog.validate import Check, shown

FORMAT = "auvlog-vehicle/1"
REPO_ROOT = Path(__file__).resolve().parents[1]


def _spec(check: str = "finite", n: int | None = None, default: Any = dataclasses.MISSING):
    """Field metadata: ``check`` in finite|positive|nonneg|any; ``n`` the list length."""
    return field(metadata={"check": check, "n": n}, default=default)


@dataclass(frozen=True)
class RigidBody:
    mass_kg: float = _spec("positive")
    I_y_kgm2: float = _spec("positive")
    I_z_kgm2: float = _spec("positive")
    length_m: float = _spec("positive")
    diameter_m: float = _spec("positive")
    z_g_m: float = _spec()
    z_b_m: float = _spec()
    gravity_m_s2: float = _spec("positive")


@dataclass(frozen=True)
class Hydrodynamics:
    """Table 1 coefficients, SNAME notation (kg, kg/m, kg m, ...)."""

    X_udot: float = _spec()
    X_uu: float = _spec()
    X_vv: float = _spec()
    X_ww: float = _spec()
    X_qq: float = _spec()
    X_rr: float = _spec()
    Y_vdot: float = _spec()
    Y_ur: float = _spec()
    Y_v: float = _spec()
    Y_vv: float = _spec()
    Z_wdot: float = _spec()
    Z_uq: float = _spec()
    Z_uw: float = _spec()
    Z_ww: float = _spec()
    M_qdot: float = _spec()
    M_qq: float = _spec()
    M_uq: float = _spec()
    M_uw: float = _spec()
    N_rdot: float = _spec()
    N_uv: float = _spec()
    N_vv: float = _spec()
    N_ur: float = _spec()


@dataclass(frozen=True)
class Geometry:
    """Lever arms of the thrusters, m (eqs. 6, 8)."""

    main_x_m: float = _spec("positive")
    main_y_m: float = _spec("positive")
    front_x_m: float = _spec("positive")
    back_x_m: float = _spec("positive")


@dataclass(frozen=True)
class Thrusters:
    """Per-thruster constants, thrusters 1..4 (eqs. 38-42)."""

    C_n: tuple[float, ...] = _spec("positive", 4)
    K_1: tuple[float, ...] = _spec("nonneg", 4)
    K_2: tuple[float, ...] = _spec("nonneg", 4)
    J_m: tuple[float, ...] = _spec("positive", 4)
    K_n: tuple[float, ...] = _spec("nonneg", 4)
    D: tuple[float, ...] = _spec("positive", 4)
    K_Q: tuple[float, ...] = _spec("positive", 4)
    K_T: tuple[float, ...] = _spec("positive", 4)
    tau: tuple[float, ...] = _spec("positive", 4)
    k_speed: tuple[float, ...] = _spec("nonneg", 4)
    torque_limit_Nm: tuple[float, ...] = _spec("nonneg", 4)
    max_thrust_N: tuple[float, ...] = _spec("positive", 4)
    motor_law: str = _spec("any", default="speed-loop")


@dataclass(frozen=True)
class Esc:
    """The constants programmed into the ESC's speed loop, per thruster (``[esc]``).

    The motor law n_r = sgn(T) sqrt(|T| / C_n), Q_m = K_1 n_r|n_r| + 2 pi K_n n_r +
    k_speed (n_r - n) runs with these, while ``[thrusters]`` describes the shaft and
    propeller as they are (eqs. 38, 41). Each key defaults to the ``[thrusters]`` value;
    k_speed and torque_limit_Nm stay in ``[thrusters]``.
    """

    C_n: tuple[float, ...]
    K_1: tuple[float, ...]
    K_n: tuple[float, ...]


ESC_CHECKS = {"C_n": "positive", "K_1": "nonneg", "K_n": "nonneg"}


@dataclass(frozen=True)
class Motor:
    """DC-motor model per thruster: I = Q_m / K_t, V = R_a I + K_e 2 pi n (K_t = K_e)."""

    R_a_ohm: tuple[float, ...] = _spec("positive", 4)
    K_e_Vs_rad: tuple[float, ...] = _spec("positive", 4)


@dataclass(frozen=True)
class Misalignment:
    """gamma_1..gamma_8 (rad) and l_1..l_12 (m) of eqs. (7)-(8)."""

    gamma_rad: tuple[float, ...] = _spec("finite", 8)
    l_m: tuple[float, ...] = _spec("finite", 12)


@dataclass(frozen=True)
class LossTruth:
    """Simulator's thrust-loss truth: lam(u) = lam0 + lam1 |u| (docs/model.md)."""

    lam0: float = _spec("nonneg")
    lam1: float = _spec("nonneg")


@dataclass(frozen=True)
class SmcGains:
    """Sliding-mode gains: surface slopes (14) and reaching-law gains k_1..k_8 (17)."""

    k_u: float = _spec("positive")
    k_psi: float = _spec("positive")
    k_z: float = _spec("positive")
    k_theta: float = _spec("positive")
    k: tuple[float, ...] = _spec("positive", 8)


@dataclass(frozen=True)
class SscGains:
    """S-plane gains per channel (surge, heave, pitch, yaw)."""

    F_max: tuple[float, ...] = _spec("positive", 4)
    k1: tuple[float, ...] = _spec("nonneg", 4)
    k2: tuple[float, ...] = _spec("nonneg", 4)
    ki: tuple[float, ...] = _spec("nonneg", 4)


@dataclass(frozen=True)
class Control:
    smc: SmcGains
    ssc: SscGains


@dataclass(frozen=True)
class TdGains:
    """TD observer gains (29)-(32), channels surge, heave, pitch, yaw."""

    b: tuple[float, ...] = _spec("nonneg", 4)
    R: tuple[float, ...] = _spec("positive", 4)
    L: tuple[float, ...] = _spec("positive", 8)
    innovation: str = _spec("any", default="rate")


@dataclass(frozen=True)
class GainObserverGains:
    """Gain observer (43) gains per thruster; ``*_paper`` are Table 2's."""

    p: tuple[float, ...] = _spec("finite", 4)
    m: tuple[float, ...] = _spec("finite", 4)
    p_paper: tuple[float, ...] = _spec("finite", 4)
    m_paper: tuple[float, ...] = _spec("finite", 4)
    max_loss_fraction: float = _spec("nonneg", default=0.5)
    """Loss compensation guard: 0 <= compensation <= this fraction of the thrust command."""


@dataclass(frozen=True)
class Observers:
    td: TdGains
    gain: GainObserverGains


@dataclass(frozen=True)
class Vehicle:
    """A vehicle file, loaded and validated. All values SI."""

    name: str
    rigid_body: RigidBody
    hydrodynamics: Hydrodynamics
    geometry: Geometry
    thrusters: Thrusters
    motor: Motor
    misalignment: Misalignment
    loss_truth: LossTruth
    control: Control
    observers: Observers
    esc: Esc | None = None
    """``[esc]``; None: the ESC runs the ``[thrusters]`` constants."""
    description: str = ""
    provenance: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def with_values(self, **sections: dict[str, Any]) -> Vehicle:
        """Copy with some values replaced, e.g. ``v.with_values(thrusters={"C_n": (1,1,1,1)})``."""
        changes: dict[str, Any] = {}
        for name, values in sections.items():
            current = getattr(self, name)
            if isinstance(current, dict):
                changes[name] = {**current, **values}
            else:
                changes[name] = dataclasses.replace(current, **values)
        return dataclasses.replace(self, **changes)

    def esc_constants(self) -> Esc:
        """The ESC's motor-law constants (``[esc]``, else those of ``[thrusters]``)."""
        t = self.thrusters
        return self.esc or Esc(C_n=t.C_n, K_1=t.K_1, K_n=t.K_n)

    def esc_vehicle(self) -> Vehicle:
        """This vehicle with the ESC's constants in ``thrusters`` (for the motor law)."""
        e = self.esc_constants()
        return self.with_values(thrusters={"C_n": e.C_n, "K_1": e.K_1, "K_n": e.K_n})

    def without_misalignment(self) -> Vehicle:
        """The same vehicle with gamma_i = 0 and l_i = 0 (H_Delta == H)."""
        return self.with_values(misalignment={"gamma_rad": (0.0,) * 8, "l_m": (0.0,) * 12})


# ----------------------------------------------------------------------------- loading
_ALLOWED_MOTOR_LAWS = ("speed-loop", "eq42")
_ALLOWED_INNOVATIONS = ("rate", "angle")


def _check_number(value: Any, check: str, where: str, path: str) -> float:
    return Check(VehicleFileError, path).number(value, where, positive=check == "positive",
                                                nonneg=check == "nonneg")


def _build(cls: type, table: Any, path: str, prefix: str) -> Any:
    if not isinstance(table, dict):
        raise VehicleFileError("expected a table", path=path, field=prefix or None)
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    known = {f.name for f in dataclasses.fields(cls)}
    for unknown in sorted(set(table) - known):
        where = f"{prefix}.{unknown}" if prefix else unknown
        raise VehicleFileError("unknown key (typo?)", path=path, field=where)
    for f in dataclasses.fields(cls):
        where = f"{prefix}.{f.name}" if prefix else f.name
        if f.name not in table:
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
                continue
            raise VehicleFileError("missing key", path=path, field=where)
        value = table[f.name]
        hint = hints[f.name]
        check, n = f.metadata.get("check", "finite"), f.metadata.get("n")
        if dataclasses.is_dataclass(hint):
            kwargs[f.name] = _build(hint, value, path, where)
        elif hint is str:
            if not isinstance(value, str):
                raise VehicleFileError(f"expected a string, got {shown(value)}", path=path,
                                       field=where)
            kwargs[f.name] = value
        elif typing.get_origin(hint) is tuple:
            if not isinstance(value, list) or (n is not None and len(value) != n):
                raise VehicleFileError(
                    f"expected a list of {n} numbers, got {shown(value)}", path=path, field=where
                )
            kwargs[f.name] = tuple(
                _check_number(x, check, f"{where}[{i}]", path) for i, x in enumerate(value)
            )
        elif hint is float:
            kwargs[f.name] = _check_number(value, check, where, path)
        elif typing.get_origin(hint) in (dict, types.GenericAlias) or hint == dict[str, Any]:
            if not isinstance(value, dict):
                raise VehicleFileError(f"expected a table, got {shown(value)}", path=path,
                                       field=where)
            kwargs[f.name] = dict(value)
        else:  # pragma: no cover - a new field type without a loader
            raise TypeError(f"no loader for {hint}")
    return cls(**kwargs)


def _esc(table: Any, thrusters: Thrusters, path: str) -> Esc:
    """``[esc]``: optional C_n, K_1, K_n (4 each), defaulting to ``[thrusters]``."""
    if not isinstance(table, dict):
        raise VehicleFileError("expected a table", path=path, field="esc")
    for unknown in sorted(set(table) - set(ESC_CHECKS)):
        raise VehicleFileError("unknown key (typo?)", path=path, field=f"esc.{unknown}")
    values: dict[str, tuple[float, ...]] = {}
    for key, check in ESC_CHECKS.items():
        value = table.get(key, getattr(thrusters, key))
        if not isinstance(value, list | tuple) or len(value) != 4:
            raise VehicleFileError(f"expected a list of 4 numbers, got {value!r}", path=path,
                                   field=f"esc.{key}")
        values[key] = tuple(_check_number(x, check, f"esc.{key}[{i}]", path)
                            for i, x in enumerate(value))
    return Esc(**values)


def vehicle_from_dict(data: dict[str, Any], path: str = "<vehicle>") -> Vehicle:
    """Validate a parsed vehicle table (see :func:`load_vehicle`)."""
    fmt = data.get("format")
    if fmt != FORMAT:
        raise VehicleFileError(f"expected format = {FORMAT!r}, got {fmt!r}", path=path, field="format")
    body = {k: v for k, v in data.items() if k not in ("format", "esc")}
    vehicle = _build(Vehicle, {**body, "source": str(path)}, str(path), "")
    if "esc" in data:
        vehicle = dataclasses.replace(vehicle, esc=_esc(data["esc"], vehicle.thrusters, path))
    if vehicle.thrusters.motor_law not in _ALLOWED_MOTOR_LAWS:
        raise VehicleFileError(
            f"expected one of {_ALLOWED_MOTOR_LAWS}, got {vehicle.thrusters.motor_law!r}",
            path=path,
            field="thrusters.motor_law",
        )
    if vehicle.observers.td.innovation not in _ALLOWED_INNOVATIONS:
        raise VehicleFileError(
            f"expected one of {_ALLOWED_INNOVATIONS}, got {vehicle.observers.td.innovation!r}",
            path=path,
            field="observers.td.innovation",
        )
    return vehicle


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load and validate a vehicle file; ``None`` loads the bundled AUV-R (vehicles/auv-r.toml)."""
    path = Path(path) if path is not None else default_vehicle_path()
    data, _ = read_toml(path, VehicleFileError)
    return vehicle_from_dict(data, str(path))


def default_vehicle_path() -> Path:
    """The bundled paper vehicle, vehicles/auv-r.toml."""
    return REPO_ROOT / "vehicles" / "auv-r.toml"


# ----------------------------------------------------------------------------- writing
def vehicle_to_dict(vehicle: Vehicle) -> dict[str, Any]:
    """The vehicle as the table :func:`vehicle_from_dict` reads (no ``source``)."""
    out: dict[str, Any] = {"format": FORMAT, "name": vehicle.name,
                           "description": vehicle.description}
    for f in dataclasses.fields(vehicle):
        value = getattr(vehicle, f.name)
        if f.name in ("name", "description", "source") or (f.name == "provenance" and not value) \
                or value is None:  # no [esc]: the ESC runs the [thrusters] constants
            continue
        out[f.name] = value if isinstance(value, dict) else dataclasses.asdict(value)
    return out


def vehicle_to_toml(vehicle: Vehicle, relative_to: str | Path | None = None) -> str:
    """Serialise a vehicle to the TOML format that :func:`load_vehicle` reads.

    Where ``vehicle.source`` is a readable vehicle file, its text is edited in place (tomlkit):
    comments, key order and the spelling of unchanged values are kept, changed values keep the
    comment beside them. Provenance source paths are written relative to ``relative_to`` (the
    folder of the file being written). The text is parsed and validated again before it is
    returned, so it always loads."""
    data = vehicle_to_dict(vehicle)
    if relative_to is not None and "provenance" in data:
        data["provenance"] = _relative_sources(data["provenance"], Path(relative_to))
    try:
        text = toml_dumps(data)
    except TypeError as err:
        raise VehicleFileError(f"cannot be written to TOML: {err}", path=vehicle.source or None,
                               field="provenance") from None
    base = _base_document(vehicle.source)
    if base is not None:
        _merge(base, tomlkit.parse(text))
        text = tomlkit.dumps(base)
    try:
        vehicle_from_dict(tomllib.loads(text), vehicle.source or "<vehicle>")
    except (tomllib.TOMLDecodeError, VehicleFileError) as err:
        raise VehicleFileError(f"would not load again ({err})", path=vehicle.source or None) from None
    return text


def write_vehicle(vehicle: Vehicle, path: str | Path) -> Path:
    """Write a vehicle file atomically (temp file, then rename), keeping the comments of the
    file it was loaded from and writing provenance paths relative to ``path``."""
    return atomic_write_text(path, vehicle_to_toml(vehicle, relative_to=Path(path).parent))


def _base_document(source: str) -> tomlkit.TOMLDocument | None:
    """The vehicle file ``source`` as an editable tomlkit document, or None when there is none
    (a vehicle built in code, or a source that is gone or no longer parses)."""
    if not source:
        return None
    try:
        return tomlkit.parse(Path(source).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomlkit.exceptions.TOMLKitError):
        return None


def _merge(old: Any, new: Any) -> None:
    """Make table ``old`` hold exactly the values of table ``new``, editing in place: keys gone
    from ``new`` are removed, equal values keep their text, changed ones their comment."""
    for key in [k for k in old if k not in new]:
        del old[key]
    for key, item in new.items():
        if key not in old:
            old[key] = item
        elif isinstance(item, dict) and isinstance(old[key], dict) and not isinstance(
                old[key], tomlkit.items.InlineTable):
            _merge(old[key], item)
        elif old[key].unwrap() != item.unwrap():
            comment, ws = old[key].trivia.comment, old[key].trivia.comment_ws
            old[key] = item
            if comment and not isinstance(item, dict):
                old[key].trivia.comment, old[key].trivia.comment_ws = comment, ws or "  "


def _relative_sources(records: Any, folder: Path) -> Any:
    """Provenance with every ``sources`` path relative to ``folder`` (as provenance() wrote
    them, relative to the working directory or absolute)."""
    if isinstance(records, list):
        return [_relative_sources(r, folder) for r in records]
    if not isinstance(records, dict):
        return records
    out = {k: _relative_sources(v, folder) for k, v in records.items()}
    if isinstance(out.get("sources"), list) and all(isinstance(p, str) for p in out["sources"]):
        out["sources"] = [os.path.relpath(Path(p).resolve(), folder.resolve()) for p in out["sources"]]
    return out
