"""Identification of thruster constants from tank tests and lake logs.

``fit_thrust_curve``, ``ThrustCurveFit`` and ``fits_to_json`` (eq. 38 from tank data) are
re-exported lazily, so that importing a light submodule does not load scipy.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["ThrustCurveFit", "fit_thrust_curve", "fits_to_json"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("auvlog.fit.thrust_curve"), name)
    raise AttributeError(f"module 'auvlog.fit' has no attribute {name!r}")
