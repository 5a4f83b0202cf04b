"""Unit conversion at the edge, with pint. Inside auvlog everything is SI (see schema.py)."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pint

from auvlog.errors import MappingError


@lru_cache(maxsize=1)
def registry() -> pint.UnitRegistry:
    """The one pint registry auvlog uses (with ``rev`` for revolution, as in rev/s).

    Parsing pint's definitions takes ~1 s of every command's start; pint keeps the parsed
    result in ``auvlog.jit.cache_folder("pint")`` (0.1 s). pint writes that cache
    non-atomically, so a file another process is writing can fail to load: then the
    definitions are parsed as without a cache.
    """
    from auvlog.jit import cache_folder

    folder = cache_folder("pint")
    try:
        ureg = pint.UnitRegistry(cache_folder=folder) if folder else pint.UnitRegistry()
    except Exception:  # a half-written cache file (EOFError, UnpicklingError, ...)
        ureg = pint.UnitRegistry()
    ureg.define("rev = revolution")
    return ureg


def conversion(unit: str, target: str, *, path: str | None = None, field: str | None = None):
    """Return ``(scale, offset)`` so that ``value_in_target = value * scale + offset``.

    Raises :class:`MappingError` for an unknown unit or one of the wrong dimension
    (rpm for a depth).
    """
    ureg = registry()
    try:
        src = ureg.Unit(unit)
    except Exception:  # pint raises several error types for bad strings
        raise MappingError(f"unknown unit {unit!r}", path=path, field=field) from None
    dst = ureg.Unit(target)
    if src.dimensionality != dst.dimensionality:
        raise MappingError(
            f"unit {unit!r} is {src.dimensionality}, expected a unit of {dst.dimensionality} "
            f"(like {target!r})",
            path=path,
            field=field,
        )
    zero = ureg.Quantity(0.0, src).to(dst).magnitude
    one = ureg.Quantity(1.0, src).to(dst).magnitude
    return one - zero, zero


def to_si(values: np.ndarray, unit: str, target: str, **where: str | None) -> np.ndarray:
    """Convert an array from ``unit`` to ``target`` (vectorized: one scale and offset)."""
    scale, offset = conversion(unit, target, **where)
    out = np.asarray(values, dtype=float) * scale
    return out + offset if offset else out


NAMED_UNITS = ("V", "A", "Pa", "N", "N*m", "W", "ohm")
"""Named SI units that replace their base-unit expansion on display (torque over energy: N*m)."""


@lru_cache(maxsize=256)
def display_unit(unit: str) -> str:
    """A unit as people write it, for headers, listings and metadata.

    Base-unit expansions become the named unit (``kg * m ** 2 / A / s ** 3`` -> ``V``,
    ``kilogram / meter / second ** 2`` -> ``Pa``, ``kg * m ** 2 / s ** 2`` -> ``N*m``), other
    expansions pint's compact form (``m / s ** 2`` -> ``m/s**2``, ``dimensionless`` -> ``1``).
    Strings already written compactly (``m/s``, ``rev/s``, ``N*m``, ``us``) and strings pint
    cannot read are returned unchanged.
    """
    if " " not in unit and "**" not in unit and unit != "dimensionless":
        return unit
    ureg = registry()
    try:
        u = ureg.Unit(unit)
    except Exception:  # pint raises several error types for bad strings
        return unit
    if u.dimensionless and ureg.Quantity(1.0, u).to("").magnitude == 1.0:
        return "1"
    for name in NAMED_UNITS:
        named = ureg.Unit(name)
        if named.dimensionality == u.dimensionality and math.isclose(
                ureg.Quantity(1.0, u).to(named).magnitude, 1.0, rel_tol=1e-12):
            return name
    return f"{u:~C}"
