"""Tracking metrics: ITAE (eq. 54) and friends."""

from __future__ import annotations

import numpy as np
import pandas as pd

from auvlog.angles import wrap_angles

TRACKED = {"u": "u_d", "psi": "psi_d", "theta": "theta_d", "z": "z_d"}
"""Tracked channel -> its set-point column."""
ANGLES = ("psi", "theta")


def itae(t: np.ndarray, e: np.ndarray) -> float:
    """Eq. (54): Phi = integral of t |e(t)| dt, trapezoidal, time from ``t[0]``.

    Units: (unit of e) s^2. NaN samples (gaps) contribute nothing.
    """
    t = np.asarray(t, dtype=float)
    e = np.abs(np.asarray(e, dtype=float))
    y = (t - t[0]) * e
    ok = np.isfinite(y[:-1]) & np.isfinite(y[1:])
    return float(np.sum(np.where(ok, 0.5 * (y[:-1] + y[1:]) * np.diff(t), 0.0)))


def tracking_errors(frame: pd.DataFrame) -> dict[str, np.ndarray]:
    """Errors x - x_d of speed, yaw, pitch and depth present in ``frame``; angles wrapped."""
    out: dict[str, np.ndarray] = {}
    for x, xd in TRACKED.items():
        if x in frame and xd in frame:
            e = frame[x].to_numpy() - frame[xd].to_numpy()
            out[x] = wrap_angles(e) if x in ANGLES else e
    return out


def itae_table(frame: pd.DataFrame, *, degrees: bool = False) -> dict[str, float]:
    """ITAE of u (m/s s^2), psi, theta (rad s^2, or deg s^2) and z (m s^2)."""
    t = frame["t"].to_numpy()
    out = {}
    for x, e in tracking_errors(frame).items():
        scale = np.degrees(1.0) if (degrees and x in ANGLES) else 1.0
        out[x] = itae(t, e * scale)
    return out
