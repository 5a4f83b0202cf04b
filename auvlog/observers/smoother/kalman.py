"""The smoother's passes: forward EKF (sequential scalar updates on the active states) and
the compiled Rauch-Tung-Striebel backward pass, over the windows of a grid."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numba import njit

from auvlog.observers.smoother.grid import _Grid
from auvlog.observers.smoother.model import (
    I_C,
    I_D,
    I_K,
    I_L,
    I_N,
    NA,
    NX,
    TWO_PI,
    SmootherNoise,
    _active,
    _initial,
    _Model,
    _qd,
    _transition,
)


@njit(cache=True)
def _propagate(Ph, Pc, nd, G, out):
    """out = Ph Pc Ph^T on the active states, for a transition whose rows nd.. are the
    identity (Ph (nd, na) holds the others); G = Ph Pc (nd, na). Cost nd na^2."""
    na = Pc.shape[0]
    for a in range(nd):
        for b in range(na):
            G[a, b] = 0.0
        for k in range(na):
            p = Ph[a, k]
            if p != 0.0:
                for b in range(na):
                    G[a, b] += p * Pc[k, b]
    for a in range(na):
        for b in range(na):
            out[a, b] = Pc[a, b]
    for a in range(nd):
        for b in range(a, nd):
            acc = 0.0
            for k in range(na):
                acc += G[a, k] * Ph[b, k]
            out[a, b] = acc
            out[b, a] = acc
        for b in range(nd, na):
            out[a, b] = G[a, b]
            out[b, a] = G[a, b]


@njit(cache=True, nogil=True)
def ekf_forward(x0, P0, act, nd, z, R, A0, KS, LIM, exo, h, n_sub, Qd, Pm, TH, HA,
                store, Xf, Xp, Pf, Phis, NU, S):
    """Forward EKF over ``z.shape[0]`` grid steps.

    The covariance lives on the active states ``act`` (sorted full indices; the first nd
    have dynamics, the measured states 0..7 are act[0..7]); the others are held exactly
    (zero variance, no noise) or feed nothing that is measured or reported. P0 (na, na),
    Qd (na,) the discrete process-noise diagonal (Q_c h) on them. z (m, 8) bin-mean
    measurements (NaN: none), R (m, 8) their variances, A0 (m, 4) the ESC's unclipped
    torque at n = 0 (N m) over the interval from step j to j+1 in A0[j], KS (4,) its speed
    gain, LIM (4,) its torque limit (0: none), exo (m, 2) [v, theta]. With ``store``: the
    filtered Xf (m, NX), predicted Xp (m, NX) means, Pf (m, na, na) and the transitions'
    dynamic rows Phis (m, nd, na) (Phis[j] maps step j-1 to j). NU, S (m, 8): innovations
    and their variances (NaN: no update).
    """
    m = z.shape[0]
    na = act.shape[0]
    x = x0.copy()
    Pc = P0.copy()
    Pn = np.empty((na, na))
    f = np.empty(5)
    f2 = np.empty(5)
    J = np.empty((NA, NX))
    Ph = np.zeros((max(nd, 1), na))
    term = np.empty((max(nd, 1), na))
    tmp2 = np.empty((max(nd, 1), na))
    G = np.empty((max(nd, 1), na))
    k1 = np.empty(NX)
    k4 = np.empty(NX)
    tmp = np.empty(NX)
    xp = np.empty(NX)
    row = np.empty(na)
    Kc = np.empty(na)
    for j in range(m):
        if j > 0:
            v = 0.5 * (exo[j - 1, 0] + exo[j, 0])
            th = 0.5 * (exo[j - 1, 1] + exo[j, 1])
            _transition(x, A0[j - 1], KS, LIM, v, th, h, n_sub, Pm, TH, HA, act, nd, f,
                        f2, J, Ph, term, tmp2, k1, k4, tmp, xp)
            # P- = Phi P Phi^T + Q
            _propagate(Ph, Pc, nd, G, Pn)
            for a in range(na):
                for b in range(na):
                    Pc[a, b] = Pn[a, b]
                Pc[a, a] += Qd[a]
            for a in range(NX):
                x[a] = xp[a]
            if store:
                Phis[j] = Ph[:nd]
        elif store:
            Phis[j] = 0.0
            for a in range(nd):
                Phis[j, a, a] = 1.0
        if store:
            Xp[j] = x
        # sequential scalar updates (R diagonal): K = P h / (h^T P h + r)
        for c in range(8):
            zc = z[j, c]
            NU[j, c] = math.nan
            S[j, c] = math.nan
            if not math.isfinite(zc):
                continue
            s = Pc[c, c] + R[j, c]
            nu = zc - x[c]
            NU[j, c] = nu
            S[j, c] = s
            for a in range(na):
                Kc[a] = Pc[a, c] / s
                row[a] = Pc[c, a]
            for a in range(na):
                x[act[a]] += Kc[a] * nu
            for a in range(na):
                for b in range(na):
                    Pc[a, b] -= Kc[a] * row[b]
        for a in range(na):
            for b in range(a + 1, na):
                sym = 0.5 * (Pc[a, b] + Pc[b, a])
                Pc[a, b] = sym
                Pc[b, a] = sym
        if store:
            Xf[j] = x
            Pf[j] = Pc


@njit(cache=True)
def _cholesky_solve(A, B, L, out):
    """out = A^-1 B for symmetric positive-definite A (n, n), B (n, n); L scratch."""
    n = A.shape[0]
    for j in range(n):
        acc = A[j, j]
        for k in range(j):
            acc -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(max(acc, 1e-300))
        for i in range(j + 1, n):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / L[j, j]
    for c in range(B.shape[1]):
        for i in range(n):
            acc = B[i, c]
            for k in range(i):
                acc -= L[i, k] * out[k, c]
            out[i, c] = acc / L[i, i]
        for i in range(n - 1, -1, -1):
            acc = out[i, c]
            for k in range(i + 1, n):
                acc -= L[k, i] * out[k, c]
            out[i, c] = acc / L[i, i]


@njit(cache=True, nogil=True)
def rts_backward(Xf, Xp, Pf, Phis, Qd, act, nd, Xs, Vs, Ps_keep, keep):
    """Rauch-Tung-Striebel backward pass on the EKF's linearization (active states).

    x_s,k = x_k + C_k (x_s,k+1 - x-_k+1), P_s,k = P_k + C_k (P_s,k+1 - P-_k+1) C_k^T,
    C_k = P_k Phi_k+1^T (P-_k+1)^-1, P-_k+1 = Phi_k+1 P_k Phi_k+1^T + Q, x-_k+1 the EKF's
    predicted mean Xp. The states outside ``act`` keep their filtered means (zero
    variance). Outputs the smoothed means Xs (m, NX), variances Vs (m, NX) and, where
    ``keep[k]``, the covariance block of the states [n_i, Delta_i, c_i, l_i, k_i] in
    Ps_keep (m, 4, 5, 5) (zero for an inactive one).
    """
    m = Xf.shape[0]
    na = act.shape[0]
    pos = np.full(NX, -1)
    for a in range(na):
        pos[act[a]] = a
    Ps = Pf[m - 1].copy()
    Pp = np.empty((na, na))
    G = np.empty((max(nd, 1), na))
    B = np.empty((na, na))
    CT = np.empty((na, na))
    L = np.zeros((na, na))
    D = np.empty((na, na))
    E = np.empty((na, na))
    dx = np.empty(na)
    for a in range(NX):
        Xs[m - 1, a] = Xf[m - 1, a]
    for k in range(m - 1, -1, -1):
        if k < m - 1:
            Ph = Phis[k + 1]
            Pk = Pf[k]
            _propagate(Ph, Pk, nd, G, Pp)
            for a in range(na):
                # a relative jitter keeps the Cholesky factor of a near-singular P- finite
                Pp[a, a] += Qd[a] + 1e-9 * Pp[a, a]
            # B = Phi P_k (= (P_k Phi^T)^T); C^T = Pp^-1 B
            for a in range(na):
                for b in range(na):
                    B[a, b] = G[a, b] if a < nd else Pk[a, b]
            _cholesky_solve(Pp, B, L, CT)
            # x_s,k = x_k + C (x_s,k+1 - x-_k+1)
            for a in range(NX):
                Xs[k, a] = Xf[k, a]
            for a in range(na):
                dx[a] = Xs[k + 1, act[a]] - Xp[k + 1, act[a]]
            for a in range(na):
                acc = 0.0
                for c in range(na):
                    acc += CT[c, a] * dx[c]
                Xs[k, act[a]] += acc
            # P_s,k = P_k + C (P_s,k+1 - Pp) C^T
            for a in range(na):
                for b in range(na):
                    D[a, b] = Ps[a, b] - Pp[a, b]
            for a in range(na):
                for b in range(na):
                    E[a, b] = 0.0
                for c in range(na):
                    q = CT[c, a]
                    if q != 0.0:
                        for b in range(na):
                            E[a, b] += q * D[c, b]
            for a in range(na):
                for b in range(a, na):
                    acc = 0.0
                    for c in range(na):
                        acc += E[a, c] * CT[c, b]
                    Ps[a, b] = Pk[a, b] + acc
                    Ps[b, a] = Ps[a, b]
        for a in range(NX):
            Vs[k, a] = 0.0
        for a in range(na):
            Vs[k, act[a]] = Ps[a, a]
        if keep[k]:
            for i in range(4):
                blk = (I_N + i, I_D + i, I_C + i, I_L + i, I_K + i)
                for a in range(5):
                    pa = pos[blk[a]]
                    for b in range(5):
                        pb = pos[blk[b]]
                        Ps_keep[k, i, a, b] = Ps[pa, pb] if pa >= 0 and pb >= 0 else 0.0


def _forward(grid: _Grid, sl: slice, noise: SmootherNoise, md: _Model,
             store: bool) -> tuple[Any, ...]:
    """Forward EKF over grid slice ``sl``: Xf, Xp, Pf, Phis, NU, S, Qd (on the active states),
    act, nd (see :func:`ekf_forward`)."""
    z, R = np.ascontiguousarray(grid.z[sl]), np.ascontiguousarray(grid.R[sl])
    m = z.shape[0]
    first = int(np.argmax(np.isfinite(z).any(axis=1)))
    x0, P0 = _initial(z[first], R[first], noise, md.prior, md.TH, md.cov_dH, md.wrench_bias,
                      md.lagged)
    Qd = _qd(noise, md.P, md.TH, md.h)
    act = _active(P0, Qd)
    na, nd = act.size, int(np.sum(act < NA))
    k = m if store else 1
    Xf, Xp = np.empty((k, NX)), np.empty((k, NX))
    Pf = np.empty((k, na, na))
    Phis = np.empty((k, nd, na))
    NU = np.empty((m, 8))
    S = np.empty((m, 8))
    Qa = np.ascontiguousarray(Qd[act])
    ekf_forward(x0, np.ascontiguousarray(P0[np.ix_(act, act)]), act, nd, z, R,
                np.ascontiguousarray(grid.A[sl]), md.KS, md.LIM,
                np.ascontiguousarray(grid.exo[sl]), md.h, md.n_sub, Qa, md.P, md.TH, md.HA,
                store, Xf, Xp, Pf, Phis, NU, S)
    return Xf, Xp, Pf, Phis, NU, S, Qa, act, nd


def _channel_loglik(NU: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Innovation log-likelihood per measured channel (8,)."""
    with np.errstate(invalid="ignore"):
        terms = -0.5 * (np.log(TWO_PI * S) + NU**2 / S)
    return np.nansum(terms, axis=0)



def _map(fn: Any, items: list[Any]) -> list[Any]:
    """``[fn(x) for x in items]`` on up to cpu_count threads (the compiled passes release
    the GIL)."""
    workers = min(len(items), os.cpu_count() or 1)
    if workers <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(fn, items))



def _loglik_windows(grid: _Grid, wins: list[tuple[int, int, int, int]], noise: SmootherNoise,
                    md: _Model) -> float:
    """Innovation log-likelihood of a reading over the kept part of every window."""
    total = 0.0
    for a, b, ka, kb in wins:
        NU, S = _forward(grid, slice(a, b), noise, md, False)[4:6]
        total += float(np.sum(_channel_loglik(NU[ka - a:kb - a], S[ka - a:kb - a])))
    return total


def _smooth_windows(grid: _Grid, wins: list[tuple[int, int, int, int]], noise: SmootherNoise,
                    md: _Model, reduce: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, ...]],
                    full: bool) -> tuple[Any, ...]:
    """Forward EKF + RTS over each window; ``reduce(Xs, Pk)`` of each window's kept rows
    (smoothed means (k, NX), [n_i, Delta_i, c_i, l_i, k_i] covariance blocks (k, 4, 5, 5)),
    arrays of k rows, joined over the grid; with ``full`` also the smoothed means Xs (m, NX),
    variances Vs, innovations NU and S (m, 8) (else None). Memory: a window's passes, the
    grid's reductions (the covariance blocks of the whole grid are never held)."""
    m = grid.t.size
    out: list[np.ndarray] = []
    Xs = Vs = NUa = Sa = None
    if full:
        Xs, Vs = np.empty((m, NX)), np.empty((m, NX))
        NUa, Sa = np.full((m, 8), np.nan), np.full((m, 8), np.nan)
    for a, b, ka, kb in wins:
        Xf, Xp, Pf, Phis, NU, S, Qd, act, nd = _forward(grid, slice(a, b), noise, md, True)
        xs = np.empty_like(Xf)
        vs = np.empty_like(Xf)
        pk = np.zeros((b - a, 4, 5, 5))
        keep = np.zeros(b - a, dtype=np.bool_)
        keep[ka - a:kb - a] = True
        rts_backward(Xf, Xp, Pf, Phis, Qd, act, nd, xs, vs, pk, keep)
        del Xf, Xp, Pf, Phis
        part = reduce(xs[ka - a:kb - a], pk[ka - a:kb - a])
        if not out:
            out = [np.empty((m, *y.shape[1:])) for y in part]
        for y, x in zip(out, part, strict=True):
            y[ka:kb] = x
        if full:
            Xs[ka:kb], Vs[ka:kb] = xs[ka - a:kb - a], vs[ka - a:kb - a]
            NUa[ka:kb], Sa[ka:kb] = NU[ka - a:kb - a], S[ka - a:kb - a]
    return tuple(out), Xs, Vs, NUa, Sa
