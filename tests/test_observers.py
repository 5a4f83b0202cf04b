"""Observer stability (linearized eigenvalues) and steady-state accuracy."""

from __future__ import annotations

import numpy as np
import pytest

from auvlog.model.dynamics import free_accel
from auvlog.model.params import pack
from auvlog.model.thruster import motor_torque, shaft_accel
from auvlog.observers.gain import gain_gains, gain_observer_step, gain_rhs
from auvlog.observers.td import td_gains, td_rhs


def _jacobian(fun, x0: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    n = len(x0)
    J = np.empty((n, n))
    for j in range(n):
        dx = np.zeros(n)
        dx[j] = eps
        J[:, j] = (fun(x0 + dx) - fun(x0 - dx)) / (2 * eps)
    return J


def _td_eigenvalues(vehicle, innovation: str) -> np.ndarray:
    """Eigenvalues of the TD observer's error dynamics at cruise (u = 0.5 m/s), with the
    exponent b -> 0 (the linear part of |x|^b arctan(x))."""
    arrays = pack(vehicle, misalignment=False, loss=False)
    G = td_gains(vehicle.observers.td, innovation)
    G[:4] = 0.0  # b_i -> 0
    y = np.array([0.5, 0, 0, 0, 0, 0, 0, 10.0, 0, 0])
    T = np.array([1.6, 0, 0, 0, 0])
    f = np.empty(5)
    free_accel(y[0], y[1], y[2], y[3], y[4], y[8], arrays.P, f)

    def rhs(xo):
        out = np.empty(10)
        td_rhs(xo, y, T, arrays.P, G, f, out)
        return out

    x0 = np.array([0.5, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    return np.linalg.eigvals(_jacobian(rhs, x0))


def test_td_rate_innovation_is_stable(vehicle):
    ev = _td_eigenvalues(vehicle, "rate")
    # theta_hat and psi_hat are open integrators of q_hat, r_hat (not fed back): two zeros
    nonzero = ev[np.abs(ev) > 1e-9]
    assert len(nonzero) == 8
    assert np.all(nonzero.real < 0)


def test_td_printed_angle_innovation_is_unstable(vehicle):
    """(31)-(32) as printed: error polynomial s^3 + R L6 s^2 + R^2 L5 / m_q has no s term."""
    ev = _td_eigenvalues(vehicle, "angle")
    assert np.any(ev.real > 1e-6)


def _gain_observer_jacobian(vehicle, which: str, n: float) -> np.ndarray:
    arrays = pack(vehicle)
    K = gain_gains(vehicle.observers.gain, which)
    ns = np.full(4, n)
    Q = np.array([motor_torque(0.87 * n * n, n, arrays.P, arrays.TH, i) for i in range(4)])

    def rhs(xg):
        out = np.empty(8)
        gain_rhs(xg, Q, ns, False, ns, ns, 0.0, arrays.P, arrays.TH, K, out)
        return out

    return _jacobian(rhs, np.concatenate([ns, np.zeros(4)]))


@pytest.mark.parametrize("which", ["designed", "paper"])
def test_gain_observer_linearization_is_stable(vehicle, which):
    ev = np.linalg.eigvals(_gain_observer_jacobian(vehicle, which, 1.5))
    assert np.all(ev.real < 0)


def _steady_loss_estimate(vehicle, which: str, loss: float = 0.5) -> float:
    """Feed the observer a shaft that carries a constant loss; return the estimate."""
    arrays = pack(vehicle)
    K = gain_gains(vehicle.observers.gain, which)
    T = 3.0
    from scipy.optimize import brentq

    n = brentq(lambda n: shaft_accel(motor_torque(T, n, arrays.P, arrays.TH, 0), n, loss,
                                     arrays.TH, 0), 0.0, 20.0)
    xg = np.concatenate([np.full(4, n), np.zeros(4)])
    ns = np.full(4, n)
    work = np.empty((6, 8))
    for _ in range(600):
        gain_observer_step(xg, np.full(4, T), ns, ns, 0.1, 0.01, arrays.P, arrays.TH, K, work)
    return xg[4]


def test_designed_gain_observer_recovers_constant_loss(vehicle):
    """Against (39) the estimate of a constant loss settles at (1 - beta) of it, with the
    bias fraction beta = (a / tau) / (a / tau - m b), a = (p + 2 pi K_n + 2 K_1 |n|) / (2 pi J_m),
    b = K_2 / (2 pi J_m) (linearized error dynamics of eq. 44, docs/model.md)."""
    est = _steady_loss_estimate(vehicle, "designed")
    t, g = vehicle.thrusters, vehicle.observers.gain
    n = np.sqrt(3.0 / t.C_n[0])  # the shaft speed of the 3 N command (loss changes it < 1 %)
    a = (g.p[0] + 2 * np.pi * t.K_n[0] + 2 * t.K_1[0] * n) / (2 * np.pi * t.J_m[0])
    b = t.K_2[0] / (2 * np.pi * t.J_m[0])
    beta = (a / t.tau[0]) / (a / t.tau[0] - g.m[0] * b)
    assert est == pytest.approx(0.5 * (1 - beta), rel=0.02)
    assert est > 0.4  # the designed set is within 20 % of the truth


def test_paper_gain_observer_estimates_almost_nothing(vehicle):
    est = _steady_loss_estimate(vehicle, "paper")
    assert abs(est) < 0.01 * 0.5  # under 1 % of the true 0.5 N (and of the wrong sign here)


def test_observer_step_is_dt_independent(vehicle):
    """Sub-stepping: one 0.5 s call equals fifty 0.01 s calls (stiff p = 20 gains)."""
    arrays = pack(vehicle)
    K = gain_gains(vehicle.observers.gain, "paper")
    n0, n1 = np.full(4, 1.0), np.full(4, 1.0)
    a = np.concatenate([np.full(4, 0.5), np.zeros(4)])
    b = a.copy()
    work = np.empty((6, 8))
    gain_observer_step(a, np.full(4, 1.0), n0, n1, 0.5, 0.01, arrays.P, arrays.TH, K, work)
    for _ in range(50):
        gain_observer_step(b, np.full(4, 1.0), n0, n1, 0.01, 0.01, arrays.P, arrays.TH, K, work)
    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
    assert np.all(np.isfinite(a))
