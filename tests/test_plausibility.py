"""The plausibility gate between fitted values and the reruns."""

from __future__ import annotations

import math

import pytest

from auvlog.plausibility import MAX_FACTOR, gate_fitted


def test_gate_refuses_implausible_values_and_keeps_the_rest(vehicle):
    mis, th = vehicle.misalignment, vehicle.thrusters
    gamma = list(mis.gamma_rad)
    gamma[2] = math.radians(5.0)       # plausible: kept
    gamma[6] = math.radians(84.4)      # the table2-stress fit: refused
    gamma[7] = math.nan                # refused
    l_m = list(mis.l_m)
    l_m[3] = -0.08                     # plausible
    l_m[6] = -0.199                    # beyond 0.1 m
    C_n = list(th.C_n)
    C_n[0] = 1.1 * C_n[0]              # plausible
    C_n[1] = (MAX_FACTOR + 0.1) * C_n[1]
    K_2 = list(th.K_2)
    K_2[3] = -0.001
    fitted = vehicle.with_values(misalignment={"gamma_rad": tuple(gamma), "l_m": tuple(l_m)},
                                 thrusters={"C_n": tuple(C_n), "K_2": tuple(K_2)})
    gate = gate_fitted(fitted, vehicle)
    keys = [r.key for r in gate.refused]
    assert keys == ["misalignment.gamma_rad[6]", "misalignment.gamma_rad[7]",
                    "misalignment.l_m[6]", "thrusters.C_n[1]", "thrusters.K_2[3]"]
    assert [r.label for r in gate.refused][:3] == ["γ_7", "γ_8", "l_7"]
    assert "84.4 deg > 10 deg" in gate.refused[0].reason
    assert gate.refused[1].reason == "not finite"
    assert "outside 1/3..3" in gate.refused[3].reason
    v = gate.vehicle
    assert v.misalignment.gamma_rad[6] == mis.gamma_rad[6] == gate.refused[0].used
    assert v.misalignment.gamma_rad[7] == mis.gamma_rad[7]
    assert v.misalignment.gamma_rad[2] == pytest.approx(math.radians(5.0))
    assert v.misalignment.l_m[6] == mis.l_m[6] and v.misalignment.l_m[3] == -0.08
    assert v.thrusters.C_n[0] == C_n[0] and v.thrusters.C_n[1] == th.C_n[1]
    assert v.thrusters.K_2[3] == th.K_2[3]


def test_gate_passes_the_vehicle_file_itself(vehicle):
    """Only fitted values are judged: the reference passes unchanged, even where it is far
    from the limits' nominal (Table 2's l = 0.2 m in a vehicle file is the user's choice)."""
    ref = vehicle.with_values(misalignment={"l_m": (0.2,) * 12})
    gate = gate_fitted(ref, ref)
    assert gate.refused == () and gate.vehicle is ref
