"""Benchmark of ``auvlog replay``: samples/s of the observers and of the smoother.

Script, not a test: ``python benchmarks/bench_replay.py [--hours H]``. A simulated 100 Hz
log (field test 1, 600 s) is tiled to the requested length (default 1 h) and replayed:

- observers: the compiled loop, all TD (29)-(32) and gain (43) observers together;
- smoother: the whole `smooth` (likelihood search, forward EKF + compiled RTS per reading)
  on the 0.1 s grid, samples of the 100 Hz log per s;
- baseline: the same observer loop with numba's JIT disabled (NUMBA_DISABLE_JIT=1 in a
  subprocess), i.e. the same equations as a plain Python loop, on a short slice.

The last line is ``RESULT observer_samples_per_s=<n> smoother_samples_per_s=<n>
baseline_samples_per_s=<n>``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]


def _log(hours: float) -> pd.DataFrame:
    from auvlog.sim import simulate

    base = simulate(ROOT / "scenarios" / "field-test-1.toml", duration_s=600.0, noise=True,
                    seed=99).frame
    reps = max(1, int(np.ceil(hours * 3600.0 / 600.0)))
    dt = float(base["t"].iloc[1] - base["t"].iloc[0])
    parts = []
    for k in range(reps):
        p = base.copy()
        p["t"] = p["t"] + k * (base["t"].iloc[-1] + dt)
        parts.append(p)
    return pd.concat(parts, ignore_index=True)


def _baseline(n: int) -> float:
    """Plain-Python observer loop (numba disabled) on ``n`` samples, in a subprocess."""
    code = (
        "import time, json, sys\n"
        "sys.path.insert(0, {!r})\n"
        "from auvlog.sim import simulate\n"
        "from auvlog.vehicle import load_vehicle\n"
        "from auvlog.replay import replay\n"
        "f = simulate({!r}, duration_s={:f}, noise=True, seed=99).frame\n"
        "v = load_vehicle()\n"
        "t0 = time.perf_counter(); replay(f, v); dt = time.perf_counter() - t0\n"
        "print(json.dumps({{'n': len(f), 's': dt}}))\n"
    ).format(str(ROOT), str(ROOT / "scenarios" / "field-test-1.toml"), n / 100.0)
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True)
    data = json.loads(out.stdout.strip().splitlines()[-1])
    return data["n"] / data["s"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0, help="log length (h) at 100 Hz")
    ap.add_argument("--baseline-samples", type=int, default=2000)
    args = ap.parse_args()

    from auvlog.observers.smoother import smooth
    from auvlog.replay import replay
    from auvlog.vehicle import load_vehicle

    veh = load_vehicle()
    log = _log(args.hours)
    n = len(log)
    replay(log.iloc[:1000], veh)  # compile / load the cache
    smooth(log.iloc[:3000], veh, q_loss_grid=None)
    t0 = time.perf_counter()
    replay(log, veh)
    t_obs = time.perf_counter() - t0
    obs_rate = n / t_obs
    print(f"observers: {n} samples ({n / 100 / 3600:.2f} h at 100 Hz) in {t_obs:.2f} s "
          f"= {obs_rate:,.0f} samples/s (all TD and gain observers)")
    t0 = time.perf_counter()
    sm = smooth(log, veh)
    t_sm = time.perf_counter() - t0
    sm_rate = n / t_sm
    print(f"smoother: {n} samples in {t_sm:.2f} s = {sm_rate:,.0f} samples/s "
          f"({sm.settings['windows']} windows, grid {sm.settings['h_s']} s, "
          f"{len(sm.log_likelihood)} likelihood grids, readings {sm.settings['readings']})")
    base = _baseline(args.baseline_samples)
    print(f"baseline: plain Python loop (NUMBA_DISABLE_JIT=1), {args.baseline_samples} "
          f"samples: {base:,.0f} samples/s; compiled speed-up {obs_rate / base:,.0f}x")
    print(f"RESULT observer_samples_per_s={obs_rate:.0f} smoother_samples_per_s={sm_rate:.0f} "
          f"baseline_samples_per_s={base:.0f}")


if __name__ == "__main__":
    main()
