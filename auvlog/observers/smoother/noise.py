"""The smoother's noise from the data: each shaft's torque noise and bias walk, the model
error of each equation of (4), the loss noise q_Delta and the walk of c_i, by maximum
likelihood of the filters' innovations."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from auvlog.model.params import C_N, J_M, K_1, K_N
from auvlog.observers.smoother.grid import _Grid
from auvlog.observers.smoother.kalman import _channel_loglik, _forward, _map
from auvlog.observers.smoother.model import GROUP_CHANNELS, TWO_PI, SmootherNoise, _Model

FORCE_SCALE_GRID = (1e-2, 1e-1, 1.0, 10.0)
"""Candidate factors on the default model-error densities ``SmootherNoise.q_force``."""
SCALE_Q_GRID = (1e-8, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2)
"""Candidate random-walk densities (1/s) of the thrust-proportional fraction c_i."""
LOSS_Q_GRID = (1e-7, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)
"""Candidate loss process-noise densities q_Delta (N^2/s) for the likelihood search."""
MEMBER_EVIDENCE = 3.0
"""Log-likelihood gain (nats; a likelihood ratio of 20) for a thruster's own q_Delta over
its group's: on field test 2 main 1 gained 1.05 by 1e-5 -> 1e-7 N^2/s, and its band then
covered 73 % (0.005 N off); dev draw 1810's main 1 gained 120 by 0.1 -> 0.01 N^2/s."""
TORQUE_Q_GRID = (1e-8, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)
"""Candidate white shaft-torque noise densities (N^2 m^2 s)."""
TORQUE_BIAS_Q_GRID = (1e-8, 1e-6, 1e-4, 1e-2)
"""Candidate torque-bias random-walk densities (N^2 m^2 / s)."""
EDGE_STEPS = 3
"""Values a search adds beyond its grid's top, each the top times the grid's last ratio, while
an optimum lies on the top (:func:`_beyond`): an optimum still there wants 10^3 x the given
top of a decade grid, not a longer grid (5 Hz draw 1907: the surge and heave model errors at
10 x the default, FORCE_SCALE_GRID's top, flagged all four thrusters; the optimum was 100 x)."""


@njit(cache=True)
def shaft_loglik(z, R, A0, ks, lim, c_n, k1, kn, jm, seg, h, n_sub, q_t, q_b, P0_b):
    """Log-likelihood of one shaft's bin means ``z`` under the shaft-only filter.

    State [n, b_Q]: 2 pi J_m dn/dt = clip(A0 - k_s n, +-lim) + b_Q - K_1 n|n| - 2 pi K_n n
    (eq. 41 with the loss torque K_2 Delta inside the bias), white torque noise q_t
    (N^2 m^2 s), bias walk q_b (N^2 m^2/s). Restarts at each new segment ``seg``.
    """
    den = TWO_PI * jm
    ll = 0.0
    n = 0.0
    b = 0.0
    p00 = p01 = p11 = 0.0
    started = False
    hs = h / n_sub
    for j in range(z.shape[0]):
        if not started or seg[j] != seg[j - 1]:
            started = math.isfinite(z[j])
            if not started:
                continue
            n, b = z[j], 0.0
            p00, p01, p11 = R[j] + 0.01, 0.0, P0_b
            continue
        a0 = A0[j - 1]
        # mean: RK4 sub-steps; slope for Phi at the start of the interval
        Q = a0 - ks * n
        clipped = lim > 0.0 and abs(Q) >= lim
        a = ((0.0 if clipped else -ks) - 2.0 * k1 * abs(n) - TWO_PI * kn) / den
        for _ in range(n_sub):
            y = n
            kk = 0.0
            for stage in range(4):
                Qs = a0 - ks * y
                if lim > 0.0:
                    Qs = min(max(Qs, -lim), lim)
                d = (Qs + b - k1 * y * abs(y) - TWO_PI * kn * y) / den
                if stage == 0:
                    kk += d
                    y = n + 0.5 * hs * d
                elif stage == 1:
                    kk += 2.0 * d
                    y = n + 0.5 * hs * d
                elif stage == 2:
                    kk += 2.0 * d
                    y = n + hs * d
                else:
                    kk += d
            n += hs / 6.0 * kk
        # Phi = exp([[a, 1/den], [0, 0]] h)
        e = math.exp(a * h)
        g = (e - 1.0) / (a * den) if a != 0.0 else h / den
        q00 = p00 * e * e + 2.0 * p01 * e * g + p11 * g * g + q_t / den**2 * h
        q01 = p01 * e + p11 * g
        q11 = p11 + q_b * h
        p00, p01, p11 = q00, q01, q11
        if math.isfinite(z[j]):
            s = p00 + R[j]
            nu = z[j] - n
            ll += -0.5 * (math.log(TWO_PI * s) + nu * nu / s)
            k0 = p00 / s
            kb = p01 / s
            n += k0 * nu
            b += kb * nu
            p00, p01, p11 = p00 - k0 * p00, p01 - k0 * p01, p11 - kb * p01
    return ll


def _group_search(grid: _Grid, win: tuple[int, int, int, int], noise: SmootherNoise,
                  md: _Model, name: str, values: tuple[float, ...],
                  used: list[bool]) -> tuple[tuple[float, ...], list[bool],
                                             dict[str, dict[float, float]]]:
    """Maximum likelihood of the noise field ``name`` over ``values`` (extended by
    :func:`_beyond`), per thruster group.

    One forward pass per value (the same value for all four thrusters); the mains take
    the value that maximizes the innovation likelihood of the u and r channels, the
    verticals that of w and q (:data:`GROUP_CHANNELS`); q_Delta's floor (no variation) only
    by :data:`MEMBER_EVIDENCE` over the grid's next value.
    """
    def trial(q: float) -> np.ndarray:
        return _trial_loglik(grid, win, noise, md, name, (float(q),) * 4)

    per = _beyond(dict(zip(map(float, values), _map(trial, list(values)), strict=True)), trial,
                  [_judge(chans) for chans in GROUP_CHANNELS if any(used[c] for c in chans)],
                  values)
    best: list[float] = []
    edges: list[bool] = []
    lls: dict[str, dict[float, float]] = {}
    for g, chans in enumerate(GROUP_CHANNELS):
        ll = {q: float(sum(v[c] for c in chans)) for q, v in per.items()}
        lls[f"{name}_" + ("mains" if g == 0 else "verticals")] = ll
        q, edge = _pick(ll) if any(used[c] for c in chans) else (getattr(noise, name)[2 * g],
                                                                  False)
        keys = sorted(ll)
        if name == "q_loss" and q == keys[0] and len(keys) > 1 and (
                ll[q] - ll[keys[1]] < MEMBER_EVIDENCE):
            # "no variation" (the floor) only with evidence over the next value: field test
            # 2's mains (the file is the plant) took 1e-7 by 1.4 nats over 1e-5 and main 1's
            # trusted band covered 67 % (0.005 N off)
            q = keys[1]
        best += [q, q]
        edges += [edge, edge]
    return tuple(best), edges, lls


def _member_search(grid: _Grid, win: tuple[int, int, int, int], noise: SmootherNoise,
                   md: _Model, name: str, values: tuple[float, ...],
                   used: list[bool]) -> tuple[tuple[float, ...], list[bool],
                                              dict[str, dict[float, float]]]:
    """Maximum likelihood of the noise field ``name`` per thruster, from ``noise``'s values
    (the group optimum of :func:`_group_search`, one of ``values``): the first thruster of
    each group over ``values``, the others held, then the second (coordinate ascent; one
    forward pass per value moves the j-th main and the j-th vertical together, each judged
    on its group's channels; extended by :func:`_beyond`). A thruster leaves the group's
    value only when its own raises the log-likelihood by :data:`MEMBER_EVIDENCE`."""
    q = list(getattr(noise, name))
    edges = [False] * 4
    lls: dict[str, dict[float, float]] = {}
    for j in (0, 1):
        def trial(v: float, j: int = j) -> np.ndarray:
            t = list(q)
            t[j] = t[2 + j] = float(v)
            return _trial_loglik(grid, win, noise, md, name, tuple(t))

        # the group's grid, as far as the group's value extended it
        grid_j = sorted({*map(float, values),
                         *(v for v in _steps(values) if v <= max(q[j], q[2 + j]))})
        per = _beyond(dict(zip(grid_j, _map(trial, grid_j), strict=True)), trial,
                      [_judge(ch) for ch in GROUP_CHANNELS if any(used[c] for c in ch)], values)
        for g, chans in enumerate(GROUP_CHANNELS):
            if any(used[c] for c in chans):
                i = 2 * g + j
                ll = {v: float(sum(p[c] for c in chans)) for v, p in per.items()}
                lls[f"{name}_{i + 1}"] = ll
                best, edge = _pick(ll)
                if ll[best] - ll[q[i]] >= MEMBER_EVIDENCE:
                    q[i], edges[i] = best, edge
    return tuple(q), edges, lls


def _judge(chans: tuple[int, ...]) -> Callable[[np.ndarray], float]:
    """The log-likelihood of channels ``chans`` from a trial's per-channel array (8,)."""
    return lambda v: float(sum(v[c] for c in chans))


def _beyond(per: dict[float, Any], trial: Callable[[float], Any],
            judges: list[Callable[[Any], float]], grid: tuple[float, ...]) -> dict[float, Any]:
    """``per`` (value -> ``trial(value)`` over ``grid``, perhaps over some of
    :func:`_steps` too) extended in place by the next of :func:`_steps` while any of
    ``judges`` (trial -> log-likelihood) has its optimum on the top."""
    for v in _steps(grid):
        if v in per:
            continue
        keys = sorted(per)
        if not any(max(keys, key=lambda q, j=j: j(per[q])) == keys[-1] for j in judges):
            break
        per[v] = trial(v)
    return per


def _steps(grid: tuple[float, ...]) -> tuple[float, ...]:
    """The :data:`EDGE_STEPS` values beyond ``grid``'s top at the ratio of its top two."""
    if len(grid) < 2:
        return ()
    return tuple(grid[-1] * (grid[-1] / grid[-2]) ** k for k in range(1, EDGE_STEPS + 1))


def _pick(ll: dict[float, float]) -> tuple[float, bool]:
    """Maximum-likelihood grid value and whether it lies on the grid's upper edge.

    The lowest value of each grid is a process negligible over any log (no variation), a
    model the family contains, so an optimum there is no misfit; an optimum at the top (of
    the grid :func:`_beyond` extended) means the data ask for more variation than any
    plausible value.
    """
    keys = sorted(ll)
    best = max(keys, key=lambda q: ll[q])
    return best, len(keys) > 1 and best == keys[-1]


def _trial_loglik(grid: _Grid, win: tuple[int, int, int, int], noise: SmootherNoise,
                  md: _Model, name: str, value: tuple[float, ...]) -> np.ndarray:
    """Innovation log-likelihood per channel (8,) of a forward pass over window ``win`` with
    the noise field ``name`` set to ``value``."""
    trial = SmootherNoise(**{**noise.__dict__, name: value})
    return _channel_loglik(*_forward(grid, slice(*win[:2]), trial, md, False)[4:6])


def estimate_noise(grid: _Grid, win: tuple[int, int, int, int], noise: SmootherNoise,
                   md: _Model, used: list[bool],
                   torque_grid: tuple[tuple[float, ...], tuple[float, ...]] | None,
                   force_grid: tuple[float, ...] | None, q_loss_grid: tuple[float, ...] | None,
                   scale_grid: tuple[float, ...] | None) -> tuple[dict[str, dict[float, float]],
                                                                  list[bool]]:
    """Set ``noise``'s densities by maximum likelihood (in place), in order: each shaft's
    q_torque [N^2 m^2 s] and q_torque_bias [N^2 m^2/s] (shaft-only filter over the whole
    log), the model error q_force of each equation of (4) from its own channel (factors on
    ``noise.q_force``), then q_Delta [N^2/s] and the walk q_scale [1/s] of c_i per group
    (forward passes over window ``win``); a grid of None keeps ``noise``'s value, an
    optimum on a grid's top extends it (:func:`_beyond`). Returns the log-likelihoods per
    grid and, per thruster, whether an optimum lay on the top edge of its extended grid."""
    TH, KS, LIM = md.TH, md.KS, md.LIM
    loglik: dict[str, dict[float, float]] = {}
    edges = [False] * 4
    if torque_grid:
        # each shaft alone: white torque noise and torque-bias walk by maximum likelihood
        qt, qb = list(noise.q_torque), list(noise.q_torque_bias)
        for i in range(4):
            c = 4 + i
            if not used[c]:
                continue

            def trial(a: float, i: int = i, c: int = c) -> dict[float, float]:
                return {b: shaft_loglik(grid.z[:, c], grid.R[:, c], grid.A[:, i], KS[i],
                                        LIM[i], TH[C_N, i], TH[K_1, i], TH[K_N, i],
                                        TH[J_M, i], grid.seg, md.h, md.n_sub, a, b,
                                        md.prior.torque_bias_Nm**2) for b in torque_grid[1]}

            per = _beyond({float(a): trial(a) for a in torque_grid[0]}, trial,
                          [lambda v: max(v.values())], torque_grid[0])
            ll_t = {a: max(v.values()) for a, v in per.items()}
            qt[i], edges[i] = _pick(ll_t)
            qb[i] = max(per[qt[i]], key=per[qt[i]].get)
            loglik[f"q_torque_{i + 1}"] = ll_t
        noise.q_torque, noise.q_torque_bias = tuple(qt), tuple(qb)
    if force_grid:
        # the model-error density of each of (4)'s equations from its own channel
        base = noise.q_force

        def trial(k: float) -> np.ndarray:
            return _trial_loglik(grid, win, noise, md, "q_force", tuple(k * q for q in base))

        per = _beyond(dict(zip(map(float, force_grid), _map(trial, list(force_grid)),
                               strict=True)), trial, [_judge((c,)) for c in range(4) if used[c]],
                     force_grid)
        qf = list(base)
        for c, name in enumerate(("X", "Z", "M", "N")):
            if used[c]:
                ll = {k: float(v[c]) for k, v in per.items()}
                loglik[f"q_force_{name}"] = ll
                k, edge = _pick(ll)
                qf[c] = k * base[c]
                for i in (0, 1) if c in GROUP_CHANNELS[0] else (2, 3):
                    edges[i] = edges[i] or edge
        noise.q_force = tuple(qf)
    if q_loss_grid:
        # maximum likelihood of the innovations (forward pass, first window), the mains
        # from the u and r channels, the verticals from w and q: the loss noise, then the
        # walk of the thrust-proportional fraction at that loss noise
        for name, values in (("q_loss", q_loss_grid), ("q_scale", scale_grid or ())):
            if values:
                best, edge, lls = _group_search(grid, win, noise, md, name, values, used)
                setattr(noise, name, best)
                loglik.update(lls)
                edges = [e or x for e, x in zip(edges, edge, strict=True)]
                if name == "q_loss":
                    # then per thruster: a group's two losses need not vary alike
                    best, edge, lls = _member_search(grid, win, noise, md, name, values, used)
                    setattr(noise, name, best)
                    loglik.update(lls)
                    edges = [e or x for e, x in zip(edges, edge, strict=True)]
    return loglik, edges
