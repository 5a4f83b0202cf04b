"""How close the thruster fit's tau is to the data's information limit (issue 10).

Per harness draw (600 s, 10 Hz lake log and its tank series, the nominal vehicle file) the
Cramer-Rao bound of ln tau of each main thruster from the data the fit sees, at the TRUE
parameters, with the fit's own noise model:

* lake: the horizontal group's normalised innovations (``auvlog.fit.propulsion.GroupModel``,
  the fit's tuned Kalman noise), weights w = s^2 tau_int per channel as
  ``auvlog.fit.estimation.solve`` computes them, the Jacobian over every constant the group
  fits (C_n, tau of both mains, lam0, lam1, the six nuisance H_Delta entries);
  CRB = [(J^T J / w)^-1]_tau,tau (nuisances profiled out, no prior), and with the prior
  [(J^T J / w + Lambda_0)^-1]_tau,tau (what the posterior can reach);
* tank: the thrust model of ``auvlog.fit.tank.steady_holds``, F = c_+- x + beta
  (x_h - L_tau x_h) over every row, per-hold noise sd from the residuals at the truth and
  the autocorrelation time of the normalised residuals, parameters c_+, c_-, beta, ln tau;
* joined: precisions add (as ``auvlog.fit.thruster._join_tank_tau`` joins them).

Compared with the fit's achieved error |ln(tau_hat / tau)| and its reported sd (95 % interval
/ 3.92). Prints one line per thruster and

``RESULT draws= crb_half_median= crb_half_p90= reported_half_median= err_over_crb_rms=
sd_over_crb_median= within15_possible=``

(half-widths 95 %, relative: exp(1.96 sd) - 1; ``within15_possible``: mains whose joined
CRB half-width is below 15 %). Usage: ``python benchmarks/bench_fit_crb.py --seeds 8801-8808``.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np

from auvlog.fit.estimation import Z95, _jacobian, _weights, tau_int
from auvlog.fit.priors import Priors, wrench_prior
from auvlog.fit.propulsion import (
    GROUP_SPECS,
    GroupModel,
    PropulsionState,
    _apply,
    _param_list,
    _read,
    initial_state,
    segments_from_frames,
)
from auvlog.fit.tank import _hold_drive, _hold_runs, _lowpass, _owners, load_tank
from auvlog.fit.tank_shaft import tank_shaft
from auvlog.fit.thruster import fit_thruster
from auvlog.harness import Ranges, draw, run_draw
from auvlog.model.params import pack


def lake_crb(frame, known, plant, noise: dict[str, float], priors: Priors
             ) -> tuple[np.ndarray, np.ndarray]:
    """sd of ln tau[1], ln tau[2] from the horizontal group at the truth: without and with
    the prior."""
    spec = GROUP_SPECS["horizontal"]
    segs, _ = segments_from_frames([frame], [])
    HD, HD_cov = wrench_prior(plant, priors)
    lt = plant.loss_truth
    truth = PropulsionState(C=np.array(plant.thrusters.C_n, float),
                            tau=np.array(plant.thrusters.tau, float),
                            lam=np.array([lt.lam0, lt.lam1]), HD=HD, sd_C=np.zeros(4),
                            sd_tau=np.zeros(4), sd_lam=np.zeros(2), HD_cov=HD_cov)
    prior = initial_state(known, priors)
    params, pcov = _param_list(spec, prior, priors, True, frozenset())
    names = [q.name for q in params]
    model = GroupModel(spec, segs, pack(known).P, truth)
    for j, ch in enumerate(spec.channels):
        model.kf[j] = (noise[f"{ch}_q"], noise[f"{ch}_R"])

    def resid(z: np.ndarray) -> np.ndarray:
        C, tau, lam, HDz = truth.C.copy(), truth.tau.copy(), truth.lam.copy(), truth.HD.copy()
        _apply(names, np.array([q.from_z(float(v)) for q, v in zip(params, z, strict=True)]),
               C, tau, lam, HDz)
        return np.nan_to_num(model.normalised(C, tau, lam, HDz), nan=0.0)

    z0 = np.array([q.to_z(_read(q.name, truth.C, truth.tau, truth.lam, truth.HD))
                   for q in params])
    r = resid(z0)
    n = r.size // 2
    w, _, _ = _weights(r, [np.arange(n), np.arange(n, 2 * n)], len(params))
    J = _jacobian(resid, z0) / np.sqrt(w)[:, None]
    info = J.T @ J
    jj = [names.index("tau[1]"), names.index("tau[2]")]
    crb = np.linalg.inv(info)
    post = np.linalg.inv(info + np.linalg.inv(pcov))
    return np.sqrt(np.diag(crb)[jj]), np.sqrt(np.diag(post)[jj])


def tank_crb(tank, tid: int, plant) -> float:
    """sd of ln tau from every row of thruster ``tid``'s series at the truth (c_+-, beta
    profiled; each row weighted by its hold's residual sd, as ``steady_holds`` weights it)."""
    d = tank[tank["thruster"] == tid].sort_values("t")
    t, n, F = (d[c].to_numpy(dtype=float) for c in ("t", "n", "F"))
    runs = _hold_runs(t, n)
    x, xh = _hold_drive(n, runs)
    i = tid - 1
    C, lam0, tau0 = plant.thrusters.C_n[i], plant.loss_truth.lam0, plant.thrusters.tau[i]
    owner = _owners(t, runs)
    fwd = x > 0

    def model(p: np.ndarray) -> np.ndarray:
        z = xh - _lowpass(t, xh, math.exp(p[3]))
        return np.where(fwd, p[0], p[1]) * x + p[2] * z

    p0 = np.array([(1 - lam0) * C, (1 - lam0) * C, lam0 * C, math.log(tau0)])
    res = F - model(p0)
    sig = np.array([max(float(np.std(res[r])), 1e-9) for r in runs])
    scale = tau_int(res / sig[owner])
    J = _jacobian(model, p0, 1e-4) / (sig[owner] * math.sqrt(scale))[:, None]
    info = J.T @ J
    if not np.all(np.isfinite(info)) or np.linalg.cond(info) > 1e14:
        return math.inf
    return float(math.sqrt(np.linalg.inv(info)[3, 3]))


def half(sd: float) -> float:
    """Relative 95 % half-width of a log-normal constant: exp(1.96 sd) - 1."""
    return math.exp(Z95 * sd) - 1.0 if math.isfinite(sd) else math.inf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="8801-8808", help="a-b (inclusive)")
    a = ap.parse_args()
    lo, _, hi = a.seeds.partition("-")
    rows = []
    priors = Priors()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(int(lo), int(hi or lo) + 1):
            log = run_draw(draw(seed, Ranges(log_rates_hz=(10.0,))), Path(tmp) / str(seed),
                           tank=True)
            plant, known = log.draw.plant, log.draw.known
            tank = load_tank(log.files["tank"])
            shafts = tank_shaft(tank, known)
            fit = fit_thruster([log.frame], known, tank=shafts)
            lake, lake_post = lake_crb(log.frame, known, plant, fit.groups["horizontal"].noise,
                                       priors)
            u = float(np.nanmedian(log.frame["u"]))
            for k, i in enumerate((1, 2)):
                tv = plant.thrusters.tau[i - 1]
                c = fit.thrusters[i].constants["tau"]
                chk = fit.thrusters[i].torque_check
                sd_rep = math.log(c.ci95[1] / c.ci95[0]) / (2 * Z95)
                s_t = tank_crb(tank, i, plant)
                joined = 1.0 / math.sqrt(lake[k] ** -2 + (s_t ** -2 if math.isfinite(s_t)
                                                          else 0.0))
                err = math.log(c.value / tv)
                lake_err = math.log(chk.get("lake_tau", c.value) / tv)
                tank_err = math.log(shafts[i].tau / tv)
                rows.append({"crb": joined, "sd": sd_rep, "err": err, "id": c.identified})
                print(f"draw {seed} T{i}: u {u:.2f} lam0 {plant.loss_truth.lam0:.3f} "
                      f"lam1 {plant.loss_truth.lam1:.3f} tau {tv:.2f} s | CRB +-: lake "
                      f"{100 * half(lake[k]):.0f}% (with prior {100 * half(lake_post[k]):.0f}%), "
                      f"tank {100 * half(s_t):.0f}%, joined {100 * half(joined):.0f}% | fit: "
                      f"err {100 * (math.exp(err) - 1):+.0f}% (lake {100 * lake_err:+.0f}%, "
                      f"tank {100 * tank_err:+.0f}% +-{100 * half(shafts[i].tau_sd_z):.0f}%), "
                      f"reported +-{100 * half(sd_rep):.0f}%"
                      f"{'' if c.identified else ' (n.i.)'}, lake reported "
                      f"+-{100 * half(chk.get('lake_tau_sd_rel', math.nan)):.0f}%", flush=True)
    crb = np.array([r["crb"] for r in rows])
    sd = np.array([r["sd"] for r in rows])
    err = np.array([r["err"] for r in rows])
    hw = np.array([half(s) for s in crb])
    print(f"load: {Path('/proc/loadavg').read_text().strip()}")
    print(f"RESULT draws={len(rows) // 2} crb_half_median={np.median(hw):.3f} "
          f"crb_half_p90={np.percentile(hw, 90):.3f} "
          f"reported_half_median={np.median([half(s) for s in sd]):.3f} "
          f"err_over_crb_rms={math.sqrt(np.mean((err / crb) ** 2)):.2f} "
          f"sd_over_crb_median={np.median(sd / crb):.2f} "
          f"within15_possible={int(np.sum(hw < 0.15))}/{len(rows)}")


if __name__ == "__main__":
    main()
