"""The classical fourth-order Runge-Kutta step, in place, for the compiled kernels.

The plant (``auvlog.sim.closed_loop``) and both observers (``auvlog.observers.td``,
``auvlog.observers.gain``) each evaluate their own right-hand side once per stage in a loop
over the four stages (one copy of it to compile, not four); these helpers are the rest of
the step, shared: for stage in 0..3, ``k = stage_slope(...)``, the right-hand side at ``tmp``
into ``k``, ``stage_point(...)``; then ``combine(...)``. ``tmp`` starts as a copy of ``x``.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, error_model="numpy", inline="always")
def stage_slope(stage, k1, k2, k3, k4):
    """The array that receives the slope of RK4 stage ``stage`` (0..3)."""
    return k1 if stage == 0 else k2 if stage == 1 else k3 if stage == 2 else k4


@njit(cache=True, error_model="numpy", inline="always")
def stage_point(stage, x, k, h, tmp, n):
    """``tmp[:n]``: where the next stage is evaluated, x + h/2 k after stages 0 and 1,
    x + h k after stage 2 (nothing after stage 3)."""
    if stage < 3:
        c = 0.5 * h if stage < 2 else h
        for j in range(n):
            tmp[j] = x[j] + c * k[j]


@njit(cache=True, error_model="numpy", inline="always")
def combine(x, h, k1, k2, k3, k4, n):
    """``x[:n]`` advanced by the step of length ``h``: x + h/6 (k1 + 2 k2 + 2 k3 + k4)."""
    for j in range(n):
        x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
