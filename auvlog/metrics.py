"""Tracking metrics: ITAE (eq. 54) and friends.

:func:`itae` is eq. (54) over the whole signal: a single non-finite sample (a gap, or a run
that diverged) makes it NaN, never a smaller number. :func:`itae_over_finite` is for logs
with gaps: the integral over the intervals whose two ends are finite (and, given
``max_step_s``, no longer than that: a gap in the time base, rows missing, is not bridged),
with the fraction of the time span they cover, so that a partial ITAE is always reported
with its coverage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from auvlog.angles import wrap_angles

TRACKED = {"u": "u_d", "psi": "psi_d", "theta": "theta_d", "z": "z_d"}
"""Tracked channel -> its set-point column."""
ANGLES = ("psi", "theta")
GAP_FACTOR = 5.0
GAP_MIN_S = 1.0
"""A time step longer than GAP_FACTOR x the median step and GAP_MIN_S (s) is a gap."""


@dataclass(frozen=True)
class PartialItae:
    """ITAE over the finite part of a signal and the fraction of the time span it covers.

    ``value`` in (unit of e) s^2, NaN if no interval is finite; ``coverage`` in [0, 1];
    ``complete`` when every sample was finite (``value`` is then eq. (54) itself).
    """

    value: float
    coverage: float
    complete: bool


def gap_threshold_s(t: np.ndarray) -> float:
    """The longest time step (s) of ``t`` that is not a gap (see :data:`GAP_FACTOR`)."""
    d = np.diff(np.asarray(t, dtype=float))
    d = d[np.isfinite(d)]
    return max(GAP_FACTOR * float(np.median(d)), GAP_MIN_S) if len(d) else math.inf


def _terms(t: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    e = np.abs(np.asarray(e, dtype=float))
    y = (t - t[0]) * e if len(t) else e
    dt = np.diff(t)
    with np.errstate(over="ignore", invalid="ignore"):
        area = 0.5 * (y[:-1] + y[1:]) * dt
    ok = np.isfinite(y[:-1]) & np.isfinite(y[1:]) & np.isfinite(dt) & np.isfinite(area)
    return area, dt, ok


def itae(t: np.ndarray, e: np.ndarray) -> float:
    """Eq. (54): Phi = integral of t |e(t)| dt, trapezoidal, time from ``t[0]``.

    Units: (unit of e) s^2. NaN if fewer than 2 samples or any sample (of ``t`` or ``e``)
    is not finite: see :func:`itae_over_finite` for signals with gaps.
    """
    area, _, ok = _terms(t, e)
    if len(area) == 0 or not ok.all():
        return math.nan
    return float(np.sum(area))


def itae_over_finite(t: np.ndarray, e: np.ndarray, *,
                     max_step_s: float | None = None) -> PartialItae:
    """Eq. (54) over the intervals whose two samples are finite, time from ``t[0]``.

    ``coverage`` = (sum of those intervals) / (t[-1] - t[0]); a gap of NaN samples adds
    nothing to ``value`` and lowers ``coverage``, and so does a time step longer than
    ``max_step_s`` (s; e.g. :func:`gap_threshold_s`), which is not bridged.
    """
    area, dt, ok = _terms(t, e)
    if max_step_s is not None:
        ok &= dt <= max_step_s
    span = float(np.nansum(np.where(np.isfinite(dt), dt, 0.0)))
    if not ok.any() or not span > 0:
        return PartialItae(math.nan, 0.0, False)
    complete = bool(ok.all())
    cov = 1.0 if complete else float(np.sum(dt[ok])) / span
    return PartialItae(float(np.sum(area[ok])), cov, complete)


def tracking_errors(frame: pd.DataFrame) -> dict[str, np.ndarray]:
    """Errors x - x_d of speed, yaw, pitch and depth present in ``frame``; angles wrapped."""
    out: dict[str, np.ndarray] = {}
    for x, xd in TRACKED.items():
        if x in frame and xd in frame:
            e = frame[x].to_numpy(dtype=float) - frame[xd].to_numpy(dtype=float)
            out[x] = wrap_angles(e) if x in ANGLES else e
    return out


def itae_table(frame: pd.DataFrame, *, degrees: bool = False) -> dict[str, float]:
    """ITAE (:func:`itae`) of u (m/s s^2), psi, theta (rad s^2, or deg s^2) and z (m s^2)."""
    t = frame["t"].to_numpy(dtype=float)
    out = {}
    for x, e in tracking_errors(frame).items():
        scale = np.degrees(1.0) if (degrees and x in ANGLES) else 1.0
        out[x] = itae(t, e * scale)
    return out


def itae_coverage_table(frame: pd.DataFrame, *, degrees: bool = False) -> dict[str, PartialItae]:
    """:func:`itae_over_finite` of each tracked channel (units as :func:`itae_table`), time
    gaps of the frame (:func:`gap_threshold_s`) not bridged."""
    t = frame["t"].to_numpy(dtype=float)
    step = gap_threshold_s(t)
    out = {}
    for x, e in tracking_errors(frame).items():
        scale = np.degrees(1.0) if (degrees and x in ANGLES) else 1.0
        out[x] = itae_over_finite(t, e * scale, max_step_s=step)
    return out
