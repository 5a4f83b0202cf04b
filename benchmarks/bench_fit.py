"""Benchmarks of ``auvlog fit`` (issue 5, item 6).

``time_thrust_curve()``: the thrust-curve fit (eq. 38, all four candidate models, AICc) on a
realistic tank dataset: 4 thrusters x 201 PWM steps (1100-1900 us by 4 us, as in the Blue
Robotics T200 tables) x 20 logged samples per step = 16,080 rows, noise 0.05 N + 2 % of |F|.
The script ends with the line ``RESULT thrust_curve_s=<s>`` (the thruster fit comes later).
"""

from __future__ import annotations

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


def main() -> None:
    thrust_curve_s = time_thrust_curve()
    print(f"RESULT thrust_curve_s={thrust_curve_s:.4f}")


if __name__ == "__main__":
    main()
