"""How well a vehicle file's constants are known before any fit: the priors of the fits.

A vehicle file states values, not uncertainties. The fits need both: a constant the data
cannot determine is *held* at the file's value, and its uncertainty must reach the intervals
of the constants that are fitted (docs/fit.md). :class:`Priors` gives one standard
deviation per kind of constant: relative (``*_rel``, the constant is positive and fitted as
its logarithm) or absolute. The defaults describe an uncalibrated vehicle: thruster
constants from a data sheet, a motor map from the label, mounting angles and lever arms
from the drawings. The user can narrow or widen them (``--prior NAME=VALUE``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from auvlog.errors import FitError
from auvlog.model.allocation import misaligned_allocation_matrix
from auvlog.vehicle import Misalignment, Vehicle

DEFAULT_FIT = ("C_n", "tau", "lam0", "lam1", "K_1", "K_n")
"""Constants ``auvlog fit thruster`` fits by default (the rest are held at their priors). K_n is
fitted: its torque 2 pi K_n n is ~16x K_1 n|n| at cruise, so a 2-4 % error in a held K_n moves
K_1 by 20-30 %."""

@dataclass(frozen=True)
class Priors:
    """One-sigma prior uncertainty of vehicle-file constants (relative or absolute, SI)."""

    C_n_rel: float = 0.3
    K_1_rel: float = 0.3
    K_2_rel: float = 0.3
    K_n_rel: float = 0.1
    J_m_rel: float = 0.1
    tau_rel: float = 0.5
    lam0: float = 0.03
    lam1: float = 0.1
    R_a_rel: float = 0.25
    K_e_rel: float = 0.25
    gamma_rad: float = math.radians(3.0)
    l_m: float = 0.03

    def with_overrides(self, items: dict[str, float]) -> Priors:
        """A copy with some fields replaced (``{"K_2_rel": 0.5}``); unknown names are a
        :class:`FitError` naming the field."""
        names = {f.name for f in dataclasses.fields(self)}
        for k, v in items.items():
            if k not in names:
                raise FitError(f"unknown prior {k!r}; choose from {', '.join(sorted(names))}",
                               field="prior")
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise FitError(f"prior {k} must be a positive number, got {v!r}", field="prior")
        return dataclasses.replace(self, **items)

    def rel(self, name: str) -> float:
        """Relative sd of a per-thruster constant (``K_1``, ``tau`` ...)."""
        return float(getattr(self, f"{name}_rel"))


def misalignment_vector(vehicle: Vehicle) -> np.ndarray:
    """[gamma_1..gamma_8, l_1..l_12] of the vehicle file (rad, m)."""
    m = vehicle.misalignment
    return np.array([*m.gamma_rad, *m.l_m], dtype=float)


def wrench_prior(vehicle: Vehicle, priors: Priors) -> tuple[np.ndarray, np.ndarray]:
    """H_Delta (eq. 7) of the vehicle file and the (20, 20) covariance of its entries
    (row-major, 5 x 4) implied by the misalignment priors, linearised at the file's values."""
    p0 = misalignment_vector(vehicle)

    def H(p: np.ndarray) -> np.ndarray:
        mis = Misalignment(gamma_rad=tuple(p[:8]), l_m=tuple(p[8:]))
        return misaligned_allocation_matrix(vehicle.geometry, mis)

    H0 = H(p0)
    J = np.zeros((20, 20))
    for j in range(20):
        d = np.zeros(20)
        d[j] = 1e-6
        J[:, j] = ((H(p0 + d) - H(p0 - d)) / 2e-6).ravel()
    S = np.diag([priors.gamma_rad ** 2] * 8 + [priors.l_m ** 2] * 12)
    return H0, J @ S @ J.T
