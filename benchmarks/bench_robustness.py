"""Robustness of the loss estimates on fresh harness draws (docs/replay.md, 'Measured').

Script, not a test: ``python benchmarks/bench_robustness.py [--draws 20] [--seed 1200]
[--duration 600] [--jobs 1] [--speed 1.0] [--rate 20]`` (the filters keep the draws of that
mission speed and log rate, taking consecutive seeds from ``--seed`` until ``--draws`` are
flown). Each draw (:mod:`auvlog.harness`: a vehicle whose C_n, K_1,
K_2 differ +-30 % from the file, misalignment +-4 deg / 5 cm, an ESC with a torque limit, a
5-20 Hz CSV or MCAP logger, a 1 m/s or 0.5 m/s mission) is flown, written, ingested, and
replayed with the vehicle file the team has (``draw.known``): the designed gain observers
(43) and the smoother; ``--jobs`` draws at a time in separate processes. Development used
seeds 0-15 at 200 s and the earlier judging sets 1000-1019 and 1100-1119 (their shortfalls
led to the signal-to-band and prior-conflict rules of the verdict), then 1200-1219 and
1300-1319 judged those rules; the conflict's second pass, the data's estimate reported when
resolved, the other reading's move in the band and the window rest were developed on
1400-1419, and judged on 1500-1519 (``--seed 1500``); the dual reading (both thrust scales)
and the data's estimate reported from 2 x its band were developed on 1600-1619 (and
1411, 1414), and judged on 1700-1719 (``--seed 1700``); the dual reading's prior in the
verdict, the held allocation entries carried as uncertainty and q_Delta per thruster were
developed on 1801-1828 (a few of them), 1411 and 1700, and judged on 1900-1919
(``--seed 1900``); the grids extended past a top-edge optimum were developed on 1907 and
checked on 2001-2016, and judged on 2100-2119 (``--seed 2100``); the mains' columns of the
heave and pitch rows of dH estimated were developed on 2002-2026 and 2100-2119 (a dozen of
them), and judged on 2500-2519 (``--seed 2500``) and on the 1 m/s, 20 Hz draws from 2600
(``--speed 1 --rate 20 --seed 2600``). Nothing is tuned here.

Truth of the loss estimand (:func:`auvlog.observers.inputs.loss_truth`): the deficit
D_i = C_n,file n_true|n_true| - F_i of delivered thrust against the vehicle file's C_n (what
``loss_smooth_i`` and ``loss_hat_i`` estimate). Per draw and thruster, on the rows 10 s
after each segment start where the truth is finite:

- ``rmse_s``, ``rmse_g``: RMSE of loss_smooth_i and of loss_hat_i against D_i (N);
- ``rms``: RMS of D_i, i.e. the RMSE of a zero estimate (N);
- ``nrmse`` = rmse_s / rms; ``vs_gain`` = rmse_s / rmse_g;
- ``cover``: fraction of rows with |loss_smooth_i - D_i| <= 2 loss_smooth_std_i;
- ``trusted``: the smoother's own verdict (``SmootherResult.observability.trusted``).

The last line is ``RESULT draws=<n> smoother_nrmse_p90=<p90 of nrmse over draws x
thrusters> smoother_vs_gain_p90=<p90 of vs_gain> band_coverage_trusted=<cover pooled over
the rows of every trusted thruster (nan if none)> false_trust=<number of trusted thrusters
with rmse_s > rms> trusted=<trusted thrusters>/<all>``. Above it: one line per draw and
thruster, the shortfalls against the targets (rmse_s <= 0.5 rmse_g and rmse_s <= rms
on every draw; mains at 1 m/s rmse_s <= 0.5 rms), each with its numbers and verdict (a
thruster not identified reports the prior, 0, so it scores rmse_s = rms; one "not trusted"
reports the data's estimate, resolved at least 2 x from zero, with a wide band), then the
mains at 1 m/s with their nrmse (and how many meet 0.5) and the seeds flown. For reference each
line also gives the RMSE against the simulator's physical loss ``loss_true_i`` (which a
C_n error of the file makes a different quantity) and of F_smooth_i against F_i.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def _row(frame, res, D: np.ndarray, i: int, ok: np.ndarray) -> dict[str, float]:
    est = res.frame[f"loss_smooth_{i}"].to_numpy()
    std = res.frame[f"loss_smooth_std_{i}"].to_numpy()
    gain = res.frame[f"loss_hat_{i}"].to_numpy()
    m = ok & np.isfinite(D) & np.isfinite(est)

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x[m] ** 2)))

    return {
        "rmse_s": rms(est - D), "rmse_g": rms(gain - D), "rms": rms(D),
        "cover_n": float(np.sum(np.abs(est - D)[m] <= 2.0 * std[m])), "n": float(m.sum()),
        "rmse_loss_true": rms(est - frame[f"loss_true_{i}"].to_numpy()),
        "rms_loss_true": rms(frame[f"loss_true_{i}"].to_numpy()),
        "rmse_F": rms(res.frame[f"F_smooth_{i}"].to_numpy() - frame[f"F_{i}"].to_numpy()),
        "trusted": float(res.smoother.observability.trusted[i - 1]),
        "prior": float(res.smoother.observability.reports_prior[i - 1]),
    }


def _fly(seed: int, duration: float) -> tuple[str, list[dict[str, float]], list[str]]:
    """One draw: flown, written, ingested, replayed; its printed lines, rows and shortfalls."""
    from auvlog.harness import Ranges, draw, run_draw
    from auvlog.observers.inputs import loss_truth
    from auvlog.replay import replay

    rows: list[dict[str, float]] = []
    short: list[str] = []
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        log = run_draw(draw(seed, Ranges(duration_s=duration)), Path(tmp) / str(seed))
        frame = log.frame.copy()
        t = frame["t"].to_numpy(dtype=float)
        for c in ("loss_true", "F", "n_true"):
            for i in range(1, 5):
                frame[f"{c}_{i}"] = log.truth_at(t, f"{c}_{i}")
    d = log.draw
    t1 = time.perf_counter()
    res = replay(frame, d.known, only="gain", smoother=True)
    el = time.perf_counter() - t1
    seg = res.frame["segment"].to_numpy()
    ok = seg >= 0
    for s in np.unique(seg[ok]):
        ok &= ~((seg == s) & (t < t[seg == s][0] + 10.0))
    speed = float(d.mission.setpoints["u_d"].value)
    lg = d.logger
    lines = [f"draw {seed}: u_d {speed:g} m/s, {lg.rate_hz:g} Hz {lg.format}, attempt "
             f"{d.attempt}, fly {t1 - t0:.0f} s, replay+smoother {el:.1f} s; C_n/file "
             + " ".join(f"{p / k:.2f}" for p, k in zip(d.plant.thrusters.C_n,
                                                       d.known.thrusters.C_n, strict=True))]
    o = res.smoother.observability
    for i in range(1, 5):
        r = _row(frame, res, loss_truth(frame, d.known, i)[0], i, ok)
        r.update(seed=seed, thruster=i, speed=speed, rate=lg.rate_hz)
        rows.append(r)
        verdict = ("trusted" if r["trusted"] else "not identified" if r["prior"]
                   else "not trusted")
        lines.append(f"  T{i} {verdict:<14} "
                     f"rms {r['rms']:.3f} smoother {r['rmse_s']:.3f} gain {r['rmse_g']:.3g} "
                     f"nrmse {r['rmse_s'] / r['rms']:.2f} cover {r['cover_n'] / r['n']:.2f} "
                     f"| vs loss_true {r['rmse_loss_true']:.3f} (rms {r['rms_loss_true']:.3f}) "
                     f"F {r['rmse_F']:.3f} N" + ("" if r["trusted"] else
                                                  f" | {'; '.join(o.reasons[i - 1])[:110]}"))
        tag = f"draw {seed} T{i}"
        if r["rmse_s"] > 0.5 * r["rmse_g"]:
            short.append(f"{tag}: smoother {r['rmse_s']:.3f} N > 0.5 x gain "
                         f"{r['rmse_g']:.3f} N ({verdict}, truth rms {r['rms']:.3f} N)")
        if r["rmse_s"] > r["rms"]:
            short.append(f"{tag}: smoother {r['rmse_s']:.3f} N > zero estimate "
                         f"{r['rms']:.3f} N ({verdict})")
        if speed >= 1.0 and i <= 2 and r["rmse_s"] > 0.5 * r["rms"]:
            short.append(f"{tag} (main, 1 m/s): smoother {r['rmse_s']:.3f} N > 0.5 x "
                         f"truth rms {r['rms']:.3f} N ({verdict})")
    return "\n".join(lines), rows, short


def _matches(seed: int, speed: float | None, rate: float | None, duration: float) -> bool:
    """Whether draw ``seed``'s mission speed (m/s) and log rate (Hz) are the filters' (None:
    any), as drawn before flying (a lost mission's redraw is checked again after)."""
    from auvlog.harness import Ranges, draw

    d = draw(seed, Ranges(duration_s=duration))
    return ((speed is None or float(d.mission.setpoints["u_d"].value) == speed)
            and (rate is None or d.logger.rate_hz == rate))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1200)
    ap.add_argument("--duration", type=float, default=600.0, help="s per mission")
    ap.add_argument("--jobs", type=int, default=1, help="draws flown in parallel processes")
    ap.add_argument("--speed", type=float, default=None,
                    help="only draws whose mission is at this speed (m/s), from consecutive seeds")
    ap.add_argument("--rate", type=float, default=None,
                    help="only draws whose log is at this rate (Hz), from consecutive seeds")
    args = ap.parse_args()

    rows: list[dict[str, float]] = []
    short: list[str] = []
    flown: list[int] = []
    seed = args.seed
    with ProcessPoolExecutor(max(1, args.jobs)) as pool:
        while len(flown) < args.draws:
            seeds = []
            while len(seeds) < args.draws - len(flown):
                if _matches(seed, args.speed, args.rate, args.duration):
                    seeds.append(seed)
                seed += 1
            for s, (text, r, sh) in zip(seeds, pool.map(_fly, seeds,
                                                        [args.duration] * len(seeds)),
                                        strict=True):
                if ((args.speed is not None and r[0]["speed"] != args.speed)
                        or (args.rate is not None and r[0]["rate"] != args.rate)):
                    print(f"draw {s}: redrawn to {r[0]['speed']:g} m/s, {r[0]['rate']:g} Hz;"
                          " left out by the filters", flush=True)
                    continue
                print(text, flush=True)
                flown.append(s)
                rows += r
                short += sh
    nrmse = np.array([r["rmse_s"] / r["rms"] for r in rows])
    vs_gain = np.array([r["rmse_s"] / r["rmse_g"] for r in rows])
    tr = [r for r in rows if r["trusted"]]
    cover = (sum(r["cover_n"] for r in tr) / sum(r["n"] for r in tr)) if tr else math.nan
    false_trust = sum(1 for r in tr if r["rmse_s"] > r["rms"])
    print("shortfalls:" if short else "shortfalls: none")
    for s in short:
        print("  " + s)
    mains = [r for r in rows if r["speed"] >= 1.0 and r["thruster"] <= 2]
    print(f"mains at 1 m/s (nrmse, target <= 0.5): "
          f"{sum(r['rmse_s'] <= 0.5 * r['rms'] for r in mains)}/{len(mains)} met")
    for r in mains:
        print(f"  draw {r['seed']:.0f} T{r['thruster']:.0f} ({r['rate']:g} Hz): nrmse "
              f"{r['rmse_s'] / r['rms']:.2f} cover {r['cover_n'] / r['n']:.2f} rms {r['rms']:.3f} N")
    print(f"seeds: {' '.join(map(str, flown))}")
    print(f"RESULT draws={len(flown)} smoother_nrmse_p90={np.percentile(nrmse, 90):.3f} "
          f"smoother_vs_gain_p90={np.percentile(vs_gain, 90):.4f} "
          f"band_coverage_trusted={cover:.3f} false_trust={false_trust} "
          f"trusted={len(tr)}/{len(rows)}")


if __name__ == "__main__":
    main()
