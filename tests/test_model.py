"""Model equations against independent checks: limits, hand values, analytic solutions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvlog.angles import wrap_angle, wrap_angles, wrap_angles_in_place
from auvlog.model.allocation import allocation_matrix, misaligned_allocation_matrix
from auvlog.model.dynamics import free_accel
from auvlog.model.params import pack
from auvlog.model.thruster import motor_torque, shaft_accel, thrust
from auvlog.sim.closed_loop import N_STATE, rk4_step
from auvlog.vehicle import Misalignment


def test_H_matches_eq6(vehicle):
    H = allocation_matrix(vehicle.geometry)
    expected = np.array([[1, 1, 0, 0], [0, 0, 0, 0], [0, 0, 1, 1], [0, 0, -0.654, 0.8],
                         [0.187, -0.187, 0, 0]])
    np.testing.assert_allclose(H, expected)


def test_no_misalignment_means_H_delta_equals_H(vehicle):
    zero = Misalignment(gamma_rad=(0.0,) * 8, l_m=(0.0,) * 12)
    np.testing.assert_allclose(
        misaligned_allocation_matrix(vehicle.geometry, zero), allocation_matrix(vehicle.geometry),
        atol=1e-15,
    )


def test_H_delta_hand_values(vehicle):
    """E_1 and E_5 of eq. (8) computed by hand for gamma_1 = 0.1, gamma_3 = 0.05, l = 0.01."""
    g = [0.1, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0]
    m = Misalignment(gamma_rad=tuple(g), l_m=(0.01,) * 12)
    HD = misaligned_allocation_matrix(vehicle.geometry, m)
    assert HD[0, 0] == pytest.approx(math.cos(0.05) * math.cos(0.1))
    assert HD[1, 0] == pytest.approx(math.cos(0.05) * math.sin(0.1))
    assert HD[3, 0] == pytest.approx(0.897 * math.sin(0.05))
    e5 = 0.177 * math.cos(0.05) * math.cos(0.1) - 0.897 * math.cos(0.05) * math.sin(0.1)
    assert HD[4, 0] == pytest.approx(e5)
    assert HD[3, 2] == pytest.approx(-0.664)  # E_3 with gamma_5 = 0


def test_allocation_round_trip(vehicle):
    arrays = pack(vehicle)
    rng = np.random.default_rng(3)
    for _ in range(20):
        T = rng.normal(size=5)
        T[1] = 0.0  # no sway actuator
        np.testing.assert_allclose(arrays.H @ (arrays.pinvH @ T), T, atol=1e-12)


def test_thrust_sign_and_value(vehicle):
    TH = pack(vehicle).TH
    assert thrust(2.0, TH, 0) == pytest.approx(0.87 * 4.0)
    assert thrust(-2.0, TH, 0) == pytest.approx(-0.87 * 4.0)


def test_paper_motor_law_is_not_self_consistent(vehicle):
    """Eq. (42) with Table 2: steady state of (41) delivers < 1 % of 1 N commanded,
    and about 30 % even with K_n = 0 (paper-reading.md)."""
    TH = pack(vehicle.with_values(thrusters={"motor_law": "eq42"})).TH
    P = pack(vehicle.with_values(thrusters={"motor_law": "eq42"})).P
    from scipy.optimize import brentq

    def delivered(T, TH):
        Q = motor_torque(T, 0.0, P, TH, 0)
        n = brentq(lambda n: shaft_accel(Q, n, 0.0, TH, 0), 0.0, 100.0)
        return thrust(n, TH, 0)

    assert delivered(1.0, TH) / 1.0 < 0.01
    TH0 = TH.copy()
    TH0[4, :] = 0.0  # K_n row
    assert delivered(10.0, TH0) / 10.0 == pytest.approx(0.297, abs=0.01)


def test_speed_loop_delivers_commanded_thrust(vehicle):
    arrays = pack(vehicle)
    from scipy.optimize import brentq

    for T in (0.5, 3.0, -2.0):
        n = brentq(lambda n, T=T: shaft_accel(motor_torque(T, n, arrays.P, arrays.TH, 0), n, 0.0,
                                              arrays.TH, 0), -20.0, 20.0)
        assert thrust(n, arrays.TH, 0) == pytest.approx(T, rel=1e-9)


def test_wrap_angle_range():
    for a, w in [(math.pi, math.pi), (-math.pi, math.pi), (3 * math.pi / 2, -math.pi / 2),
                 (0.1, 0.1), (-7.0, -7.0 + 2 * math.pi)]:
        assert wrap_angle(a) == pytest.approx(w)


def test_wrap_angles_in_place_equals_wrap_angles_bit_for_bit():
    """The in-place form and the compiled scalar form skip the modulo where it is exact; the
    bits must not move, on blocks that take the sum (headings in 0..360 deg, angles within
    3 pi) and on those that fall back (huge values, NaN)."""
    rng = np.random.default_rng(7)
    two_pi = 2 * math.pi
    edge = [0.0, -0.0, math.pi, two_pi, np.nextafter(3 * math.pi, 0), np.nan]
    fast = np.concatenate([edge, rng.uniform(0, two_pi, 70000),
                           np.radians(rng.uniform(0, 360, 70000)),
                           rng.uniform(-math.pi, 3 * math.pi, 70000)])
    d = np.pi - fast
    assert np.nanmin(d) > -two_pi and np.nanmax(d) < two_pi  # every block takes the sum
    slow = np.concatenate([edge, [-math.pi, 3 * math.pi, -3 * math.pi, 1e300, -1e300],
                           rng.uniform(-50, 50, 5000), rng.normal(0, 1e6, 1000)])
    for a in (fast, slow, np.concatenate([fast, slow])):
        want = wrap_angles(a)
        got = a.copy()
        wrap_angles_in_place(got)
        ok = ~np.isnan(want)
        assert np.array_equal(np.isnan(got), ~ok)
        assert np.array_equal(got[ok].view(np.int64), want[ok].view(np.int64))
        scalar = np.array([wrap_angle(x) for x in a])
        assert np.array_equal(np.isnan(scalar), ~ok)
        assert np.array_equal(scalar[ok].view(np.int64), want[ok].view(np.int64))


def test_pitch_restoring_term(vehicle):
    """(z_g W - z_b B) sin(theta) of eq. (4) with W = m g: hand value at rest."""
    P = pack(vehicle).P
    out = np.empty(5)
    free_accel(0.0, 0.0, 0.0, 0.0, 0.0, 0.2, P, out)
    assert out[3] == pytest.approx(-0.0187 * 44.1 * 9.81 * math.sin(0.2) / (8.098 + 5.43))


def _coast(dt: float, vehicle, u0: float = 1.0) -> float:
    """Surge coast-down from ``u0`` with thrusters stopped; returns u(10 s)."""
    arrays = pack(vehicle, misalignment=False, loss=False)
    s = np.zeros(N_STATE)
    s[0] = u0
    work = np.empty((6, N_STATE))
    for _ in range(round(10.0 / dt)):
        rk4_step(s, np.zeros(4), dt, arrays.P, arrays.TH, arrays.HD, work)
    return s[0]


def test_rk4_fourth_order_on_coast_down(vehicle):
    """m_u du/dt = X_uu u^2 has u(t) = u0 / (1 + a u0 t), a = -X_uu / m_u; halving dt
    cuts the RK4 error about 16x."""
    a = 6.44 / (44.1 + 2.52)
    exact = 1.0 / (1.0 + a * 10.0)
    e1 = abs(_coast(1.0, vehicle) - exact)
    e2 = abs(_coast(0.5, vehicle) - exact)
    assert 12.0 < e1 / e2 < 20.0
    assert abs(_coast(0.01, vehicle) - exact) < 1e-10


def test_reverse_coast_down_decelerates(vehicle):
    """Drag X_uu u|u| opposes the motion both ways: backing at u0 = -1 m/s coasts down as
    u(t) = u0 / (1 + a |u0| t), the mirror of the forward run (X_uu u^2 as printed in eq. 4
    would speed the vehicle up backwards)."""
    a = 6.44 / (44.1 + 2.52)
    assert _coast(0.01, vehicle, u0=-1.0) == pytest.approx(-1.0 / (1.0 + a * 10.0), abs=1e-10)
    P = pack(vehicle).P
    out = np.empty(5)
    free_accel(-0.5, 0.0, 0.0, 0.0, 0.0, 0.0, P, out)
    assert out[0] == pytest.approx(6.44 * 0.25 / (44.1 + 2.52))


@pytest.mark.parametrize("controller", ["smc", "ssc"])
def test_pitch_error_is_wrapped(vehicle, controller):
    """A pitch set-point 2 pi away from the measured pitch is no error at all."""
    from auvlog.controllers.smc import smc_control, smc_gains
    from auvlog.controllers.ssc import ssc_control, ssc_gains
    from auvlog.model.dynamics import free_accel

    P = pack(vehicle).P
    y = np.array([0.5, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 2.0, 0.05, 0.3])
    forces = []
    for theta_d in (0.1, 0.1 + 2 * math.pi, 0.1 - 2 * math.pi):
        sp = np.zeros(11)
        sp[[0, 2, 5, 8]] = 0.5, 0.3, 2.0, theta_d
        out = np.empty(5)
        if controller == "smc":
            f = np.empty(5)  # the nominal terms of eq. (12) at y, as the closed loop shares them
            free_accel(y[0], y[1], y[2], y[3], y[4], y[8], P, f)
            smc_control(y, sp, 0.0, np.zeros(4), P, smc_gains(vehicle.control.smc), True, f,
                        out)
        else:
            ssc_control(y, sp, np.zeros(2), ssc_gains(vehicle.control.ssc), True, out)
        forces.append(out[3])
    assert forces[0] != 0.0
    assert forces[1] == pytest.approx(forces[0], rel=1e-9)
    assert forces[2] == pytest.approx(forces[0], rel=1e-9)
