"""The smoother's verdict per thruster (docs/replay.md, 'Verdict'): inputs, prior-data
conflict, grid edges, innovation consistency (NIS), signal to band."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from auvlog.model.params import K_2, K_N, K_SPEED, TAU
from auvlog.observers.inputs import InputIssue
from auvlog.observers.smoother.grid import _Grid
from auvlog.observers.smoother.model import (
    GROUP_CHANNELS,
    GROUP_OF,
    I_C,
    I_H,
    I_K,
    TWO_PI,
    SmootherNoise,
    SmootherPrior,
)

SIGNAL_TO_BAND = 3.0
"""A trusted loss's estimate rms is at least this many times its band's rms: with error e ~
band, the truth's rms is then >= 2 e, so the estimate beats half of it (docs/replay.md)."""
REPORT_SIGNAL = 2.0
"""An untrusted loss reports the data's estimate (not the prior's 0) only if its rms is at
least this many times its band's rms: the truth's rms is then about sqrt(2^2 - 1) e = 1.7 e
or more, so the estimate beats a zero estimate (docs/replay.md)."""
RESOLUTION = 0.05
"""A trusted loss has a band (rms std) of at most this fraction of the thruster's thrust."""
PRIOR_CONFLICT = 3.0
"""A constant unknown smoothed more than this many prior std from the file's value is a
prior-data conflict: the thruster is not trusted (harness draw 1003: dH_X1 at 7.9 std, the
mains' bands covering 16 % and 9 %)."""
NIS_MAX = 2.0
"""A channel whose mean normalized innovation squared exceeds this fails the consistency test."""
EDGE_INFLATION = 2.0
"""Band factor of an estimate whose likelihood optimum lies on the edge of its grid."""


@dataclass
class Observability:
    """Per-thruster verdict on the loss estimate (see docs/replay.md, 'Verdict').

    prior_std_N, posterior_std_N (rms of the band over the log), estimate_rms_N [N]; the
    loss the shaft alone would resolve in 10 s if its model were exact [N]; the worst NIS of
    the thruster's channels; its q_Delta [N^2/s]; whether a likelihood optimum lay on a grid's
    top edge; the factor its band was widened by; trusted, the reasons when not; whether it
    reports the prior (not trusted and not resolved from zero, a prior-data conflict or an
    input that cannot be right) rather than the data's estimate; one note.
    """

    prior_std_N: list[float]
    posterior_std_N: list[float]
    estimate_rms_N: list[float]
    shaft_resolution_N: list[float]
    nis: list[float]
    q_loss: list[float]
    ml_edge: list[bool]
    band_inflation: list[float]
    trusted: list[bool]
    reasons: list[list[str]]
    reports_prior: list[bool]
    notes: list[str]

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def prior_std(g: np.ndarray, lag: np.ndarray, prior: SmootherPrior, noise: SmootherNoise,
              TH: np.ndarray) -> np.ndarray:
    """Prior std [N] (m, 4) of the deficit D = c g + k l + Delta under the dual reading:
    sqrt(sigma_c^2 g^2 + sigma_k^2 l^2 + q_Delta tau / 2), g = C_n n|n| (eq. 38) and l its
    lag through (39) [N] (m, 4), c and k independent, Delta at the stationary spread of (39)."""
    return np.sqrt((prior.thrust_scale * g) ** 2 + (prior.lag_scale * lag) ** 2
                   + np.asarray(noise.q_loss) * TH[TAU] / 2.0)


def _verdict(grid: _Grid, D: np.ndarray, sD: np.ndarray, F: np.ndarray, lag: np.ndarray,
             NU: np.ndarray, S: np.ndarray, settled: np.ndarray, noise: SmootherNoise,
             prior: SmootherPrior, TH: np.ndarray, used: list[bool], edges: list[bool],
             issues: list[InputIssue], conflict: list[tuple[int, float]]) -> Observability:
    """Per-thruster verdict: trusted only when every test passes (docs/replay.md).

    - inputs: no channel of the thruster (or of the vehicle) fails :func:`check_inputs`;
    - prior consistency: no c_k nor estimated entry of column k of dH, k in its group
      (mains or verticals, which share the channels that split their thrust), lies more
      than :data:`PRIOR_CONFLICT` prior std from the file's value (``conflict``: the worst
      (state index, distance) per thruster); the linearized band cannot hold a bilinear
      model pulled that far (c_i and a column's scale trade against each other);
    - likelihood: neither its q_Delta nor its shaft's q_torque lies on a grid edge;
    - consistency: on each channel that sees it (mains u, r, n_i; verticals w, q, n_i) the
      mean normalized innovation squared NIS = mean(nu^2 / s) is at most :data:`NIS_MAX`;
    - resolution: the estimate's rms is at least :data:`SIGNAL_TO_BAND` x the band's rms
      (resolved from zero, so its error is well below the truth's size), the band below
      0.8 x the rms of :func:`prior_std` (the data made it narrow; ``lag`` the thrust through
      (39)'s lag [N] (m, 4)) and at most RESOLUTION x the rms thrust.

    A thruster not trusted reports the prior's mean (no deficit) when the data do not
    resolve its estimate from zero (rms below :data:`REPORT_SIGNAL` x the band's), contradict
    the priors, or one of its inputs cannot be right; otherwise (resolved 2-3 x, a grid
    edge, a failed NIS, a wide band) the data's estimate, with the covering band of
    :func:`_apply_verdict`.

    A failed NIS widens the band by sqrt(NIS), a grid edge by :data:`EDGE_INFLATION`.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        e2 = NU**2 / S
    ok = settled[:, None] & np.isfinite(e2)
    nis_c = np.array([float(np.mean(e2[ok[:, c], c])) if ok[:, c].any() else math.nan
                      for c in range(8)])
    sig_n = np.array([math.sqrt(float(np.median(grid.R[:, 4 + i]))) if used[4 + i] else math.nan
                      for i in range(4)])
    rate = 1.0 / float(np.median(np.diff(grid.t))) if grid.t.size > 1 else 1.0
    out = Observability([], [], [], [], [], [], [], [], [], [], [], [])
    sd_prior = prior_std(F + D, lag, prior, noise, TH)[settled]
    for i in range(4):
        g = F[settled, i] + D[settled, i]  # C_n n|n| (eq. 38)
        pr = float(np.sqrt(np.mean(sd_prior[:, i] ** 2))) if g.size else math.nan
        po = float(np.sqrt(np.mean(sD[settled, i] ** 2))) if settled.any() else math.nan
        rms = float(np.sqrt(np.mean(D[settled, i] ** 2))) if settled.any() else math.nan
        chans = [c for c in (*GROUP_CHANNELS[GROUP_OF[i]], 4 + i) if math.isfinite(nis_c[c])]
        nis = max((nis_c[c] for c in chans), default=math.nan)
        # the loss the shaft alone resolves in 10 s, if the shaft model were exact:
        # steady dn/dDelta = -K_2 / (k_speed + 2 K_1 |n| + 2 pi K_n)
        s_n = TH[K_2, i] / (TH[K_SPEED, i] + TWO_PI * TH[K_N, i])
        resol = float(sig_n[i]) / math.sqrt(max(1.0, 10.0 * rate)) / s_n if s_n else math.inf
        reasons = [str(iss) for iss in issues if i + 1 in iss.thrusters]
        j, k = conflict[i]
        to_prior = bool(reasons) or not (k <= PRIOR_CONFLICT and REPORT_SIGNAL * po <= rms)
        if not k <= PRIOR_CONFLICT:
            col = (j - I_C + 1) if j < I_H else (j - I_K + 1) if j >= I_K else (j - I_H) % 4 + 1
            name = (f"c_{col}" if j < I_H else f"k_{col}" if j >= I_K
                    else f"dH_{'XZMN'[(j - I_H) // 4]}{col}")
            reasons.append(f"{name} lies {k:.3g} prior std from the file (> {PRIOR_CONFLICT:g}):"
                           " the data contradict the model's priors")
        if edges[i]:
            reasons.append("a likelihood optimum (q_Delta or q_torque) lies on its grid's edge:"
                           " the noise model does not fit")
        if not math.isfinite(nis) or nis > NIS_MAX:
            reasons.append(f"innovations inconsistent (NIS {nis:.3g} > {NIS_MAX:g})")
        if not REPORT_SIGNAL * po <= rms:
            reasons.append(f"not resolved from zero (std {po:.3g} N vs estimate rms {rms:.3g} N,"
                           f" needs {REPORT_SIGNAL:g} x to be reported, {SIGNAL_TO_BAND:g} x to be"
                           " trusted)")
        elif not SIGNAL_TO_BAND * po <= rms:
            reasons.append(f"resolved from zero only {rms / po:.2g} x (std {po:.3g} N vs estimate"
                           f" rms {rms:.3g} N, needs {SIGNAL_TO_BAND:g} x to be trusted)")
        if not po < 0.8 * pr:
            reasons.append(f"the data barely narrow the prior (std {po:.3g} N, prior {pr:.3g} N)")
        thrust_rms = float(np.sqrt(np.mean(g**2))) if g.size else math.nan
        if not po <= RESOLUTION * thrust_rms:
            reasons.append(f"band wider than {100 * RESOLUTION:g} % of the thrust (std {po:.3g} N,"
                           f" thrust rms {thrust_rms:.3g} N)")
        infl = 1.0
        if math.isfinite(nis) and nis > NIS_MAX:
            infl = math.sqrt(nis)
        if edges[i]:
            infl = max(infl, EDGE_INFLATION)
        trusted = not reasons
        out.prior_std_N.append(pr)
        out.posterior_std_N.append(po)
        out.estimate_rms_N.append(rms)
        out.shaft_resolution_N.append(resol)
        out.nis.append(nis)
        out.q_loss.append(noise.q_loss[i])
        out.ml_edge.append(edges[i])
        out.band_inflation.append(infl)
        out.trusted.append(trusted)
        out.reasons.append(reasons)
        out.reports_prior.append(not trusted and to_prior)
        out.notes.append(
            f"thruster {i + 1}: loss (deficit vs the file's C_n) rms {rms:.3g} N, std {po:.3g} N"
            f" (prior {pr:.3g} N), NIS {nis:.3g}, q_Delta {noise.q_loss[i]:.3g} N^2/s -- "
            + ("trusted" if trusted else ("not identified (reports the prior): " if to_prior
                                          else "not trusted (the data's estimate, wide band): ")
               + "; ".join(reasons)))
    return out


def _conflict(Xs: np.ndarray, settled: np.ndarray, prior: SmootherPrior,
              cov_dH: np.ndarray) -> list[tuple[int, float]]:
    """Prior-data conflict per thruster: the worst (state index, distance in prior std) of
    the constant unknowns of its group's columns (c_k, k_k, the estimated entries of dH)
    from the file's values, rms of the smoothed means ``Xs`` over the ``settled`` rows (a
    k_k held at 0 is never in conflict)."""
    sd = np.r_[np.full(4, prior.thrust_scale), np.sqrt(np.diag(cov_dH))]
    conflict = []
    sel = settled if settled.any() else np.ones(Xs.shape[0], dtype=bool)
    for i in range(4):
        js = [(I_C + i, sd[i]), (I_K + i, prior.lag_scale)] + [
            (I_H + 4 * a + i, sd[4 + 4 * a + i]) for a in range(4)]
        z = {j: float(np.sqrt(np.mean(Xs[sel, j] ** 2))) / s for j, s in js if s > 0.0}
        conflict.append(max(z.items(), key=lambda kv: kv[1]) if z else (I_C + i, 0.0))
    # the thrusters of a group share the vehicle channels that split their thrust: a conflict
    # in one column leaves the other's share unexplained too
    return [max((conflict[k] for k in range(4) if GROUP_OF[k] == GROUP_OF[i]),
                key=lambda jk: jk[1]) for i in range(4)]


def _apply_verdict(obs: Observability, D: np.ndarray, sD: np.ndarray, F: np.ndarray,
                   sF: np.ndarray, lag: np.ndarray, prior: SmootherPrior, noise: SmootherNoise,
                   TH: np.ndarray) -> None:
    """Widen the bands by ``obs.band_inflation``; a thruster not trusted gets the band
    max(prior std, |D| + band) [N] (:func:`prior_std`, ``lag`` the lagged thrust [N]),
    which covers both zero and the data's estimate, and one that ``obs.reports_prior``
    reports the prior's mean (D = 0, F = C_n n|n|) (in place)."""
    g = F + D  # C_n n|n| (eq. 38)
    sd_prior = prior_std(g, lag, prior, noise, TH)
    for i in range(4):
        sD[:, i] *= obs.band_inflation[i]
        sF[:, i] *= obs.band_inflation[i]
        if not obs.trusted[i]:
            # a band that covers the prior std of c_i g + k_i l + Delta_i and the data's
            # reading
            pr = sd_prior[:, i]
            sD[:, i] = np.maximum(pr, np.abs(D[:, i]) + sD[:, i])
            sF[:, i] = np.maximum(pr, np.abs(D[:, i]) + sF[:, i])
        if obs.reports_prior[i]:
            # not identified: the prior's mean, no deficit, F = C_n n|n|
            D[:, i] = 0.0
            F[:, i] = g[:, i]
