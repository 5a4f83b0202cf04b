"""Benchmarks of ``auvlog fit`` (issue 5, item 6).

``time_thrust_curve()``: the thrust-curve fit (eq. 38, all four candidate models, AICc) on a
realistic tank dataset: 4 thrusters x 201 PWM steps (1100-1900 us by 4 us, as in the Blue
Robotics T200 tables) x 20 logged samples per step = 16,080 rows, noise 0.05 N + 2 % of |F|.
``time_thruster_fit()``: the thruster fit (eqs. 4, 9, 38, 39, 41; docs/fit.md) on a 600 s,
10 Hz log, all four thrusters (target: under 10 s on a 2-core machine). Accuracy on unseen
vehicles is ``bench_fit_draws.py``. The script ends with the line
``RESULT thrust_curve_s=<s> thruster_fit_s=<s> evaluations=<n> thruster_fit_4x_gaps_s=<s>
per_copy_ratio=<r>`` (the 4x log: four copies with 30 s gaps; a ratio near 1 is linear cost).
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time

import numpy as np
import pandas as pd

from auvlog.fit import fit_thrust_curve


def tank_dataset(seed: int = 0, steps: int = 201, samples: int = 20) -> pd.DataFrame:
    """Synthetic bollard test of four thrusters with a dead band and fwd/rev asymmetry."""
    rng = np.random.default_rng(seed)
    pwm = np.linspace(1100.0, 1900.0, steps)
    frames = []
    for i, (c_fwd, c_rev) in enumerate([(0.87, 0.70), (0.90, 0.72), (0.84, 0.68), (0.88, 0.71)]):
        n_step = np.sign(pwm - 1500.0) * np.maximum(np.abs(pwm - 1500.0) - 25.0, 0.0) / 400 * 8.0
        n = np.repeat(n_step, samples) * (1.0 + 0.01 * rng.normal(size=steps * samples))
        F0 = np.where(n > 0, c_fwd, c_rev) * n * np.abs(n)
        F = F0 + rng.normal(size=n.size) * (0.05 + 0.02 * np.abs(F0))
        frames.append(pd.DataFrame({"thruster": i + 1, "n": n, "F": F}))
    return pd.concat(frames, ignore_index=True)


def time_thrust_curve(repeats: int = 3) -> float:
    """Seconds (best of ``repeats``) for :func:`fit_thrust_curve` on :func:`tank_dataset`."""
    data = tank_dataset()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fits = fit_thrust_curve(data)
        best = min(best, time.perf_counter() - t0)
    models = ", ".join(f"{k}: {f.model}" for k, f in fits.items())
    print(f"thrust-curve fit: {len(data)} rows, 4 thrusters ({models}): {best:.4f} s")
    return best


def time_thruster_fit() -> tuple[float, int]:
    """Seconds and model evaluations of :func:`auvlog.fit.thruster.fit_thruster` (all 4
    thrusters; the default constants C_n, tau, K_1, K_n per thruster and the loss scale
    lam0, lam1) on a 600 s, 10 Hz field-test-1 log made as ``sample_logs/`` is: nominal
    vehicle file in the controller and the ESC, the true vehicle of
    :func:`auvlog.synth.true_vehicle` in the plant, every channel point-sampled to 10 Hz.
    Numba compilation is excluded (one warm-up fit on 60 s first)."""
    from auvlog.errors import FitError
    from auvlog.fit.thruster import fit_thruster
    from auvlog.sim import simulate
    from auvlog.synth import true_vehicle
    from auvlog.vehicle import REPO_ROOT, load_vehicle

    vehicle = load_vehicle()
    frame = simulate(REPO_ROOT / "scenarios" / "field-test-1.toml", vehicle=vehicle,
                     plant=true_vehicle(vehicle), duration_s=600.0, noise=True, seed=1).frame
    log = frame.iloc[::10].reset_index(drop=True)
    with contextlib.suppress(FitError):  # compile
        fit_thruster([log.iloc[:600]], vehicle, thrusters=(1,), fit=("K_1",))
    t0 = time.perf_counter()
    fit = fit_thruster([log], vehicle)
    seconds = time.perf_counter() - t0
    print(f"thruster fit: {len(log)} rows, thrusters {sorted(fit.thrusters)}, "
          f"{len(fit.fitted)} constants each: {seconds:.3f} s, {fit.evaluations} model evaluations")
    return seconds, fit.evaluations


def time_repeated_fit(copies: int = 4) -> float:
    """Seconds of the same thruster fit on ``copies`` copies of the 600 s log, 30 s gaps
    between them (issue 12 item 4: cost linear in log length, no failure on gaps)."""
    from auvlog.fit.thruster import fit_thruster
    from auvlog.sim import simulate
    from auvlog.synth import true_vehicle
    from auvlog.vehicle import REPO_ROOT, load_vehicle

    vehicle = load_vehicle()
    frame = simulate(REPO_ROOT / "scenarios" / "field-test-1.toml", vehicle=vehicle,
                     plant=true_vehicle(vehicle), duration_s=600.0, noise=True, seed=1).frame
    log = frame.iloc[::10].reset_index(drop=True)
    span = float(log["t"].iloc[-1] - log["t"].iloc[0]) + 30.0
    big = pd.concat([log.assign(t=log["t"] + k * span) for k in range(copies)],
                    ignore_index=True)
    t0 = time.perf_counter()
    fit = fit_thruster([big], vehicle)
    seconds = time.perf_counter() - t0
    print(f"thruster fit, {copies} copies with gaps: {len(big)} rows: {seconds:.3f} s, "
          f"{fit.evaluations} model evaluations, {len(fit.warnings)} warnings")
    return seconds


def plain_cost_per_row_evaluation() -> float:
    """Seconds per (model evaluation x log row) of the same thruster fit with numba's JIT
    disabled (NUMBA_DISABLE_JIT=1, a subprocess): the plain-Python baseline, on 30 s of log."""
    code = (
        "import time, json\n"
        "from auvlog.fit.thruster import fit_thruster\n"
        "from auvlog.sim import simulate\n"
        "from auvlog.synth import true_vehicle\n"
        "from auvlog.vehicle import REPO_ROOT, load_vehicle\n"
        "v = load_vehicle()\n"
        "f = simulate(REPO_ROOT / 'scenarios' / 'field-test-1.toml', vehicle=v, plant=true_vehicle(v),\n"
        "             duration_s=30.0, noise=True, seed=1).frame.iloc[::10].reset_index(drop=True)\n"
        "t0 = time.perf_counter(); fit = fit_thruster([f], v, thrusters=(1,), fit=('K_1',))\n"
        "print(json.dumps({'s': time.perf_counter() - t0, 'e': fit.evaluations, 'rows': len(f)}))\n"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True,
                         text=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return r["s"] / (r["e"] * r["rows"])


def main() -> None:
    thrust_curve_s = time_thrust_curve()
    thruster_fit_s, evaluations = time_thruster_fit()
    compiled = thruster_fit_s / (evaluations * 6001)
    plain = plain_cost_per_row_evaluation()
    print(f"thruster-fit model cost per evaluation per log row: compiled {compiled * 1e9:.0f} ns, "
          f"plain Python (NUMBA_DISABLE_JIT=1) {plain * 1e9:.0f} ns: ratio {plain / compiled:.0f}x "
          "(the plain run fits one thruster, the compiled one two per group: the ratio understates)")
    repeated_s = time_repeated_fit(4)
    print(f"RESULT thrust_curve_s={thrust_curve_s:.4f} thruster_fit_s={thruster_fit_s:.3f} "
          f"evaluations={evaluations} thruster_fit_4x_gaps_s={repeated_s:.3f} "
          f"per_copy_ratio={repeated_s / (4 * thruster_fit_s):.2f}")


if __name__ == "__main__":
    main()
