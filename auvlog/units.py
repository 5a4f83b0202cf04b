"""Unit conversion at the edge, with pint. Inside auvlog everything is SI (see schema.py)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pint

from auvlog.errors import MappingError


@lru_cache(maxsize=1)
def registry() -> pint.UnitRegistry:
    """The one pint registry auvlog uses (with ``rev`` for revolution, as in rev/s)."""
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
