"""The compiled group filter (auvlog.fit.propulsion.group_filter) against a plain reference:
the same prediction-error filter written as eqs. (4), (9), (38), (39) read, per RK4 stage,
through the simulator's own free_accel."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auvlog.fit.propulsion import group_filter
from auvlog.model.dynamics import free_accel
from auvlog.model.params import M_Q, M_R, M_U, M_W, pack
from auvlog.vehicle import load_vehicle

_free = free_accel.py_func


def _decay_ref(x, exo, k, da, db, P):
    from auvlog.model.params import M_QQ, M_UQ, MASS, N_UR, X_UU, Z_G, Z_UW, Z_WW
    u = x[0] if da == 0 else exo[k, 0]
    w = x[0] if da == 2 else exo[k, 2]
    q = x[1] if db == 3 else exo[k, 3]
    out = []
    for d in (da, db):
        if d == 0:
            out.append(2.0 * P[X_UU] * abs(u) / P[M_U])
        elif d == 4:
            out.append(P[N_UR] * u / P[M_R])
        elif d == 2:
            out.append((P[Z_UW] * u + 2.0 * P[Z_WW] * abs(w)) / P[M_W])
        else:
            out.append((2.0 * P[M_QQ] * abs(q) - P[M_UQ] * u - P[MASS] * P[Z_G] * w) / P[M_Q])
    return out


def _rhs_ref(x, k, b, da, db, exo, n_in, C, tau, lam0, lam1, HD, P):
    k1 = min(k + 1, exo.shape[0] - 1)
    nu = exo[k] + b * (exo[k1] - exo[k])
    nu[da], nu[db] = x[0], x[1]
    f = np.empty(5)
    _free(*nu[:6], P, f)
    lam = lam0 + lam1 * abs(nu[0])
    dx = np.empty(6)
    fa = fb = 0.0
    for i in range(4):
        n = n_in[k, i] + b * (n_in[k1, i] - n_in[k, i])
        F0 = C[i] * n * abs(n)
        dx[2 + i] = (lam * F0 - x[2 + i]) / tau[i]
        fa += HD[da, i] * (F0 - x[2 + i])
        fb += HD[db, i] * (F0 - x[2 + i])
    dx[0] = f[da] + fa / (P[M_U] if da == 0 else P[M_W])
    dx[1] = f[db] + fb / (P[M_R] if db == 4 else P[M_Q])
    return dx


def _filter_ref(da, db, t, exo, n_in, C, tau, lam0, lam1, HD, P, kf, h_max):
    N = t.size
    e, s, loss = np.full((N, 2), np.nan), np.full((N, 2), np.nan), np.full((N, 4), np.nan)
    lam = lam0 + lam1 * abs(exo[0, 0])
    x = np.array([exo[0, da], exo[0, db], *(lam * C * n_in[0] * np.abs(n_in[0]))])
    Pk = kf[:, 1].copy()
    for k in range(N):
        if k > 0:
            dt = t[k] - t[k - 1]
            sub = max(1, math.ceil(dt / h_max - 1e-9))
            h = dt / sub
            a = _decay_ref(x, exo, k - 1, da, db, P)
            for j in range(sub):
                args = (k - 1,)
                r1 = _rhs_ref(x, *args, j / sub, da, db, exo, n_in, C, tau, lam0, lam1, HD, P)
                r2 = _rhs_ref(x + 0.5 * h * r1, *args, (j + 0.5) / sub, da, db, exo, n_in, C,
                              tau, lam0, lam1, HD, P)
                r3 = _rhs_ref(x + 0.5 * h * r2, *args, (j + 0.5) / sub, da, db, exo, n_in, C,
                              tau, lam0, lam1, HD, P)
                r4 = _rhs_ref(x + h * r3, *args, (j + 1.0) / sub, da, db, exo, n_in, C, tau,
                              lam0, lam1, HD, P)
                x = x + h / 6.0 * (r1 + 2.0 * r2 + 2.0 * r3 + r4)
            for jj in range(2):
                phi = math.exp(min(max(a[jj] * dt, -50.0), 5.0))
                Pk[jj] = phi * phi * Pk[jj] + kf[jj, 0] * dt
            if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > 1e4:
                return e, s, loss, False
        for jj in range(2):
            y = exo[k, (da, db)[jj]]
            S = max(Pk[jj] + kf[jj, 1], 1e-30)
            if math.isfinite(y):
                e[k, jj], s[k, jj] = y - x[jj], math.sqrt(S)
                g = Pk[jj] / S
                x[jj] += g * (y - x[jj])
                Pk[jj] *= 1.0 - g
        loss[k] = x[2:]
    return e, s, loss, True


def _segment(seed: int, N: int = 120, dofs: tuple[int, int] = (0, 4)):
    rng = np.random.default_rng(seed)
    dt = np.full(N - 1, 0.1)
    dt[[10, 40]] = [0.23, 0.35]  # sub-stepped intervals (h_max 0.1 s)
    dt[20:30] = 0.05
    t = np.concatenate([[0.0], np.cumsum(dt)])
    exo = np.column_stack([0.8 + 0.1 * np.sin(0.2 * t), 0.02 * rng.normal(size=N),
                           0.05 * np.sin(0.3 * t), 0.03 * np.cos(0.25 * t),
                           0.05 * np.sin(0.15 * t), 0.05 * np.sin(0.1 * t)])
    exo += 0.005 * rng.normal(size=exo.shape)
    exo[[5, 60], dofs[0]] = np.nan  # a measured velocity missing (innovation NaN)
    exo[[7, 61], dofs[1]] = np.nan
    n = np.column_stack([3 + np.sin(0.2 * t), 2.5 + np.cos(0.3 * t), np.sin(0.4 * t),
                         -0.5 + 0.5 * np.cos(0.2 * t)]) + 0.02 * rng.normal(size=(N, 4))
    return t, exo, n


@pytest.mark.parametrize("dofs", [(0, 4), (2, 3)])
@pytest.mark.parametrize("seed", [3, 11])
def test_group_filter_matches_the_plain_reference(dofs, seed):
    arr = pack(load_vehicle())
    t, exo, n = _segment(seed, dofs=dofs)
    rng = np.random.default_rng(seed + 1)
    C = 0.9 + 0.1 * rng.random(4)
    tau = 0.5 + 3.0 * rng.random(4)
    HD = arr.HD[:5] + 0.05 * rng.normal(size=(5, 4))
    kf = np.array([[1e-2, 1e-4], [2e-3, 3e-5]])
    N = t.size
    e, s, loss = np.empty((N, 2)), np.empty((N, 2)), np.empty((N, 4))
    ok = group_filter(*dofs, t, exo, n, C, tau, 0.03, 0.15, HD, arr.P, kf, 0.1, e, s, loss)
    e_r, s_r, loss_r, ok_r = _filter_ref(*dofs, t, exo, n, C, tau, 0.03, 0.15, HD, arr.P, kf,
                                         0.1)
    assert ok and ok_r
    for got, ref in ((e, e_r), (s, s_r), (loss, loss_r)):
        assert np.array_equal(np.isnan(got), np.isnan(ref))
        fin = np.isfinite(ref)
        assert np.max(np.abs(got[fin] - ref[fin]) / (1e-300 + np.abs(ref[fin]))) < 1e-12


def test_group_filter_stops_where_the_state_blows_up():
    arr = pack(load_vehicle())
    t, exo, n = _segment(5, 80)
    n[30:] *= 1e4
    N = t.size
    e, s, loss = np.empty((N, 2)), np.empty((N, 2)), np.empty((N, 4))
    args = (t, exo, n, np.ones(4), np.ones(4), 0.03, 0.15, arr.HD, arr.P,
            np.array([[1e-4, 1e-4], [1e-4, 1e-4]]), 0.1)
    ok = group_filter(0, 4, *args, e, s, loss)
    _, _, loss_r, ok_r = _filter_ref(0, 4, *args)
    assert not ok and not ok_r
    k = int(np.argmax(np.isnan(loss_r[:, 0])))
    assert k >= 30 and np.all(np.isnan(loss[k:])) and np.all(np.isnan(e[k:]))
    assert np.allclose(loss[:k], loss_r[:k], rtol=1e-12, atol=0.0)
