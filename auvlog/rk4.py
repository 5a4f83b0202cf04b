"""The classical fourth-order Runge-Kutta step, in place, for the compiled kernels.

The plant (``auvlog.sim.closed_loop``) and both observers (``auvlog.observers.td``,
``auvlog.observers.gain``) write their four stages out (the right-hand side at ``tmp`` into
``k1``..``k4``, each followed by ``stage_point``) and end with ``combine``; ``tmp`` starts as
a copy of ``x``. Written out, each stage's slope array is fixed at compile time: a loop over
stages selecting an array per stage costs reference-count calls and half the speed.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy", inline="always")
def stage_point(x, k, c, tmp, n):
    """``tmp[:n]`` = x + c k, where the next stage is evaluated: c = h/2 after stages 1 and
    2, c = h after stage 3."""
    for j in range(n):
        tmp[j] = x[j] + c * k[j]


@njit(cache=True, error_model="numpy", inline="always")
def combine(x, h, k1, k2, k3, k4, n):
    """``x[:n]`` advanced by the step of length ``h``: x + h/6 (k1 + 2 k2 + 2 k3 + k4)."""
    for j in range(n):
        x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
