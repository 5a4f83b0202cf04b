"""Identification on unseen vehicles (issue 10): fresh harness draws, scored against truth.

Each draw (``auvlog.harness.draw(seed, Ranges(log_rates_hz=(10.0,)))``: a 600 s, 10 Hz lake
log of a vehicle whose thruster constants, loss, misalignment and motor map differ from the
nominal file) is fitted with the *nominal* vehicle file (``draw.known``):

* ``auvlog.fit.thruster.fit_thruster`` (default constants, K_1 and K_n joined to the draw's
  tank series by ``auvlog.fit.tank_shaft.tank_shaft``) and ``validate`` on a second mission of
  the same vehicle (``another_mission``);
* ``auvlog.fit.misalignment.misalignment_from_replay`` (the code path of ``replay
  --write-vehicle`` and the report);
* ``auvlog.fit.thrust_curve.fit_thrust_curve`` on the draw's tank series.

Scores: the lake C_n against the plant's propeller constant (eq. 38; the fit models the loss
separately), the tank C_n against the steady bollard constant (1 - lam0) C_n. Per draw the
worse main thruster counts; a constant that is not identified is scored at the value the fit
reports (the vehicle file's). Coverage is over every reported constant (all thrusters, the
loss scale; identified or not). ``false_identifiable``: angles declared identifiable more
than 3 sd from the truth. Prints one line per draw and

``RESULT draws= K1_err_p90= tau_err_p90= Cn_err_p90= ci_coverage= false_identifiable=
fit_failures= ...``

``K1_within5`` counts every draw (a K_1 not identified scores the file's value);
``K1_within5_identified`` only the draws whose mains' K_1 are both identified (``K1_identified``
of them); likewise ``tau_within15`` and ``tau_within15_identified`` (``tau_identified``), and
``tau_ni_covered``: of the draws with a main's tau not identified, those whose every main tau
interval contains the truth; ``tau_covered``: draws whose both mains' tau intervals (joined
with the tank's) contain the truth; ``tau_tank_covered``: the tank's own tau intervals
(all four thrusters, where the tank bounds tau) that contain the truth;
``tau_tank_halfwidth_median``: the tank's own 95 % half-width (the worse main per draw);
``tau_lake_within15``: the lake's tau alone (before the join) within 15 %. ``K1_tank_within5``,
``K1_lake_within5``: the tank's and the lake's estimates alone, before they are joined;
``K1_lake_halfwidth_median_slow/fast``: the lake's own 95 % half-width at 0.5 and 1 m/s;
``tank_lake_disagree``: draws whose mains' tank and lake K_1, K_n disagree (chi^2 >
``TANK_CHI2_WARN``, a ``tank`` warning).

Usage: ``python benchmarks/bench_fit_draws.py [--seeds 7001-7024] [--out DIR] [--jobs N]``.
"""

from __future__ import annotations

import argparse
import functools
import math
import multiprocessing
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from auvlog.fit.misalignment import misalignment_from_replay
from auvlog.fit.tank import load_tank
from auvlog.fit.tank_shaft import tank_shaft
from auvlog.fit.thrust_curve import fit_thrust_curve
from auvlog.fit.thruster import TANK_CHI2_WARN, fit_thruster, validate
from auvlog.harness import Ranges, another_mission, draw, run_draw


def _seeds(text: str) -> list[int]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b or a) + 1))


def score_draw(seed: int, out: Path) -> dict[str, float | str]:
    d = draw(seed, Ranges(log_rates_hz=(10.0,)))
    log = run_draw(d, out / f"draw-{seed}", tank=True)
    val = run_draw(another_mission(log.draw), out / f"draw-{seed}-val")
    truth = log.draw.truth_dict()["plant"]
    row: dict[str, float | str] = {"seed": seed, "speed": float(np.nanmedian(log.frame["u"])),
                                   "current": log.draw.logger.current,
                                   "voltage": log.draw.logger.voltage}
    tank = load_tank(log.files["tank"])
    t0 = time.perf_counter()
    try:
        shafts = tank_shaft(tank, log.draw.known)
        fit = fit_thruster([log.frame], log.draw.known, tank=shafts)
        v = validate(fit, [val.frame])
    except Exception as err:  # a fit must never fail on a valid log: count it
        row["failure"] = f"fit_thruster: {type(err).__name__}: {err}"
        return row
    row["fit_s"] = time.perf_counter() - t0
    row["validation_score"] = v["score"]
    inside = total = 0
    inside_id = total_id = 0
    for label, c in fit.constants().items():
        name, _, idx = label.partition("[")
        tv = truth[name][int(idx[:-1]) - 1] if idx else truth[name]
        ok = c.ci95[0] <= tv <= c.ci95[1]
        inside += ok
        total += 1
        if c.identified:
            inside_id += ok
            total_id += 1
    row.update(inside=inside, total=total, inside_id=inside_id, total_id=total_id)
    for name in ("K_1", "tau", "C_n"):
        errs, ident, covered = [], [], []
        for i in (1, 2):
            c = fit.thrusters[i].constants[name]
            errs.append(abs(c.value / truth[name][i - 1] - 1.0))
            ident.append(c.identified)
            covered.append(c.ci95[0] <= truth[name][i - 1] <= c.ci95[1])
        row[f"{name}_err"] = max(errs)
        row[f"{name}_id"] = all(ident)
        row[f"{name}_covered"] = all(covered)
    # the 95 % half-width of the reported K_1 (tank + lake) and tau (relative), identified or
    # not: 1.96 sd sqrt(ratio)
    row["K_1_half"] = max(1.959964 * fit.priors.K_1_rel
                          * math.sqrt(fit.thrusters[i].constants["K_1"].info_ratio) for i in (1, 2))
    row["tau_half"] = max(1.959964 * fit.priors.tau_rel
                          * math.sqrt(fit.thrusters[i].constants["tau"].info_ratio) for i in (1, 2))
    row["K_1_tank_err"] = max(abs(shafts[i].K_1 / truth["K_1"][i - 1] - 1.0) for i in (1, 2))
    # the tank's tau alone (all four thrusters: its 95 % interval where it bounds tau) and the
    # mains' tau signed errors (joined), for the per-draw line
    tau_t = [(shafts[i].tau, shafts[i].tau_sd_z, truth["tau"][i - 1]) for i in sorted(shafts)]
    row["tau_tank_bounded"] = sum(math.isfinite(sd) for _, sd, _ in tau_t)
    row["tau_tank_covered"] = sum(abs(math.log(v / tv)) <= 1.959964 * sd
                                  for v, sd, tv in tau_t if math.isfinite(sd))
    row["tau_tank_half"] = max(math.exp(1.959964 * shafts[i].tau_sd_z) - 1.0 for i in (1, 2))
    row["tau_lake_err"] = max(abs(fit.thrusters[i].torque_check.get(
        "lake_tau", fit.thrusters[i].constants["tau"].value) / truth["tau"][i - 1] - 1.0)
        for i in (1, 2))
    row["tau_signed"] = " ".join(
        f"{100 * (fit.thrusters[i].constants['tau'].value / truth['tau'][i - 1] - 1):+.0f}"
        f"{'' if math.isfinite(shafts[i].tau_sd_z) else '(lake)'}" for i in (1, 2))
    chk = [fit.thrusters[i].torque_check for i in (1, 2)]
    row["K_1_lake_err"] = max(abs(c["lake_K_1"] / truth["K_1"][i] - 1.0) for i, c in enumerate(chk))
    row["chi2"] = max(c["tank_lake_chi2"] for c in chk)
    row["K_1_lake_half"] = max(1.959964 * c["lake_K_1_sd_rel"] for c in chk)
    try:
        mis = misalignment_from_replay(log.frame, None, log.draw.known)
        g_true = np.asarray(truth["gamma_rad"])
        z = np.abs(mis.gamma_rad - g_true) / mis.gamma_std
        row["gamma_identified"] = int(sum(mis.identifiable_gamma))
        row["gamma_false"] = int(sum(bool(i) and zz > 3 for i, zz in zip(
            mis.identifiable_gamma, z, strict=True)))
        l_true = np.asarray(truth["l_m"])
        zl = np.abs(mis.l_m - l_true) / mis.l_std
        row["l_identified"] = int(sum(mis.identifiable_l))
        row["l_false"] = int(sum(bool(i) and zz > 3 for i, zz in zip(
            mis.identifiable_l, zl, strict=True)))
    except Exception as err:
        row["failure"] = f"misalignment: {type(err).__name__}: {err}"
    tf = fit_thrust_curve(tank, source=str(log.files["tank"]))
    row["tank_Cn_err"] = max(abs(f.C_n / truth["bollard_C_n"][int(k) - 1] - 1.0)
                             for k, f in tf.items())
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="7001-7024", help="a-b (inclusive); fresh seeds")
    ap.add_argument("--out", type=Path, default=None, help="keep the draws here")
    ap.add_argument("--jobs", type=int, default=1, help="draws fitted in parallel")
    args = ap.parse_args()
    seeds = _seeds(args.seeds)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        rows = []
        with multiprocessing.Pool(args.jobs) as pool:
            scored = pool.imap(functools.partial(score_draw, out=out), seeds)
            for s, r in zip(seeds, scored, strict=True):
                rows.append(r)
                if "failure" in r and "fit_s" not in r:
                    print(f"draw {s}: FAILED {r['failure']}", flush=True)
                    continue
                print(f"draw {s}: u {r['speed']:.2f} m/s, I {r['current']}, V {r['voltage']}: "
                      f"K_1 {100 * r['K_1_err']:.1f}%{'' if r['K_1_id'] else ' (n.i.)'} "
                      f"{'' if r['K_1_covered'] else 'NOT covered '}(tank alone "
                      f"{100 * r['K_1_tank_err']:.1f}%, lake alone {100 * r['K_1_lake_err']:.1f}% "
                      f"+-{100 * r['K_1_lake_half']:.0f}%, "
                      f"chi2 {r['chi2']:.1f}) "
                      f"(data +-{100 * r['K_1_half']:.1f}%), "
                      f"tau {100 * r['tau_err']:.1f}%{'' if r['tau_id'] else ' (n.i.)'} "
                      f"(data +-{100 * r['tau_half']:.0f}%, tank +-{100 * r['tau_tank_half']:.0f}%, "
                      f"lake alone {100 * r['tau_lake_err']:.0f}%; mains {r['tau_signed']}%), "
                      f"C_n {100 * r['C_n_err']:.2f}%, covered {r['inside']}/{r['total']}, "
                      f"gamma id {r.get('gamma_identified')} false {r.get('gamma_false')}, "
                      f"l id {r.get('l_identified')} false {r.get('l_false')}, "
                      f"tank C_n {100 * r['tank_Cn_err']:.2f}%, validation {r['validation_score']:.3f}, "
                      f"{r['fit_s']:.0f} s" + (f", {r['failure']}" if "failure" in r else ""),
                      flush=True)
    df = pd.DataFrame(rows)
    ok = df[df["fit_s"].notna()] if "fit_s" in df else df.iloc[:0]

    def p90(c: str) -> float:
        return float(np.percentile(ok[c], 90)) if len(ok) else math.nan

    idk = ok[ok["K_1_id"].astype(bool)]
    idt, nit = ok[ok["tau_id"].astype(bool)], ok[~ok["tau_id"].astype(bool)]
    slow, fast = ok[ok["speed"] < 0.75], ok[ok["speed"] >= 0.75]
    fails = int(df["failure"].notna().sum()) if "failure" in df else 0
    cov = float(ok["inside"].sum() / ok["total"].sum()) if len(ok) else math.nan
    cov_id = float(ok["inside_id"].sum() / max(ok["total_id"].sum(), 1)) if len(ok) else math.nan
    print(f"RESULT draws={len(df)} K1_err_p90={p90('K_1_err'):.4f} tau_err_p90={p90('tau_err'):.4f} "
          f"Cn_err_p90={p90('C_n_err'):.4f} ci_coverage={cov:.3f} "
          f"false_identifiable={int(ok['gamma_false'].sum())} fit_failures={fails} "
          f"K1_within5={float((ok['K_1_err'] < 0.05).mean()):.2f} "
          f"K1_identified={int(ok['K_1_id'].sum())} "
          f"K1_within5_identified={float((idk['K_1_err'] < 0.05).mean()):.2f} "
          f"K1_tank_within5={float((ok['K_1_tank_err'] < 0.05).mean()):.2f} "
          f"K1_lake_within5={float((ok['K_1_lake_err'] < 0.05).mean()):.2f} "
          f"tank_lake_disagree={int((ok['chi2'] > TANK_CHI2_WARN).sum())} "
          f"K1_halfwidth_median={float(ok['K_1_half'].median()):.3f} "
          f"K1_lake_halfwidth_median_slow={float(slow['K_1_lake_half'].median()):.3f} "
          f"K1_lake_halfwidth_median_fast={float(fast['K_1_lake_half'].median()):.3f} "
          f"tau_within15={float((ok['tau_err'] < 0.15).mean()):.2f} "
          f"tau_identified={len(idt)} "
          f"tau_halfwidth_median={float(ok['tau_half'].median()):.3f} "
          f"tau_within15_identified={float((idt['tau_err'] < 0.15).mean()):.2f} "
          f"tau_ni_covered={int(nit['tau_covered'].sum())}/{len(nit)} "
          f"tau_covered={int(ok['tau_covered'].sum())}/{len(ok)} "
          f"tau_tank_covered={int(ok['tau_tank_covered'].sum())}/"
          f"{int(ok['tau_tank_bounded'].sum())} "
          f"tau_tank_halfwidth_median={float(ok['tau_tank_half'].median()):.3f} "
          f"tau_lake_within15={float((ok['tau_lake_err'] < 0.15).mean()):.2f} "
          f"Cn_within2={float((ok['C_n_err'] < 0.02).mean()):.2f} "
          f"ci_coverage_identified={cov_id:.3f} false_identifiable_l={int(ok['l_false'].sum())} "
          f"tank_Cn_err_max={float(ok['tank_Cn_err'].max()):.4f} "
          f"validation_worse={int((ok['validation_score'] > 1).sum())}")


if __name__ == "__main__":
    main()
