"""Benchmark of ``auvlog replay``: samples/s of the observers and of the smoother.

Script, not a test: ``python benchmarks/bench_replay.py [--hours H] [--no-smoother]``. A
simulated 100 Hz log (field test 1, 600 s) is tiled to the requested length (default 1 h):

- observers: ``auvlog.replay.replay`` (all TD (29)-(32) and gain (43) observers, with its
  input checks, RMSE and result frame), samples of the log per s of wall time;
- plain: the floor it is judged against, in the same run: a compiled loop over the same
  samples that calls the simulator's step functions ``td_observer_step`` and
  ``gain_observer_step`` once per sample on (n, k) input arrays, nothing else (no checks,
  no frame);
- smoother (skipped with ``--no-smoother``): the whole ``smooth`` (likelihood search, forward
  EKF + compiled RTS per reading) on the 0.1 s grid, samples of the 100 Hz log per s;
- interpreted: the observer replay with numba's JIT disabled (NUMBA_DISABLE_JIT=1 in a
  subprocess) on a short slice.

The last line is ``RESULT observer_samples_per_s=<n> plain_samples_per_s=<n>
observer_vs_plain=<ratio> smoother_samples_per_s=<n or nan> interpreted_samples_per_s=<n>``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from numba import njit

from auvlog.observers.gain import gain_observer_step
from auvlog.observers.td import td_observer_step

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


@njit(cache=True)
def _plain_loop(t, Y, Tc, Tpd, Nm, h_max, P, TH, G, K, xo_out, xg_out):
    """The observers' step functions once per sample, nothing else (one segment)."""
    xo = np.zeros(10)
    xg = np.zeros(8)
    work_td = np.empty((6, 10))
    work_g = np.empty((6, 8))
    for k in range(1, t.shape[0]):
        td_observer_step(xo, Y[k], Tc[k - 1], t[k] - t[k - 1], h_max, P, G, work_td)
        gain_observer_step(xg, Tpd[k - 1], Nm[k - 1], Nm[k], t[k] - t[k - 1], h_max, P, TH, K,
                           work_g)
        xo_out[k] = xo
        xg_out[k] = xg


def _plain(log: pd.DataFrame, veh: object) -> float:
    """Seconds of :func:`_plain_loop` over ``log``."""
    from auvlog.model.params import pack
    from auvlog.observers.gain import gain_gains
    from auvlog.observers.td import td_gains

    a = pack(veh, misalignment=False, loss=False)
    n = len(log)
    Y = log[["u", "v", "w", "q", "r", "x", "y", "z", "theta", "psi"]].to_numpy(dtype=float)
    Tc = np.zeros((n, 5))
    Tc[:, [0, 2, 3, 4]] = log[["X", "Z", "M", "N"]].to_numpy(dtype=float)
    Tpd = log[[f"T_pd_{i}" for i in range(1, 5)]].to_numpy(dtype=float)
    Nm = log[[f"n_{i}" for i in range(1, 5)]].to_numpy(dtype=float)
    args = (log["t"].to_numpy(dtype=float), Y, Tc, Tpd, Nm, 0.01 * (1 + 1e-9), a.P, a.TH,
            td_gains(veh.observers.td), gain_gains(veh.observers.gain))
    _plain_loop(*(x[:100] if isinstance(x, np.ndarray) else x for x in args),
                np.empty((100, 10)), np.empty((100, 8)))
    t0 = time.perf_counter()
    _plain_loop(*args, np.empty((n, 10)), np.empty((n, 8)))
    return time.perf_counter() - t0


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
    ap.add_argument("--repeat", type=int, default=3, help="interleaved runs, median taken")
    ap.add_argument("--no-smoother", action="store_true", help="skip the smoother's part")
    args = ap.parse_args()

    from auvlog.observers.smoother import smooth
    from auvlog.replay import replay
    from auvlog.vehicle import load_vehicle

    print(f"load before: {Path('/proc/loadavg').read_text().strip()}")
    veh = load_vehicle()
    log = _log(args.hours)
    n = len(log)
    replay(log.iloc[:1000], veh)  # compile / load the cache
    obs, plain = [], []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        replay(log, veh)
        obs.append(time.perf_counter() - t0)
        plain.append(_plain(log, veh))
    t_obs, t_plain = float(np.median(obs)), float(np.median(plain))
    obs_rate, plain_rate = n / t_obs, n / t_plain
    print(f"observers: {n} samples ({n / 100 / 3600:.2f} h at 100 Hz) in {t_obs:.2f} s "
          f"= {obs_rate:,.0f} samples/s (replay(): all TD and gain observers, checks, frame)")
    print(f"plain: step functions once per sample, one thread: {t_plain:.2f} s = "
          f"{plain_rate:,.0f} samples/s; replay / plain = {obs_rate / plain_rate:.2f}")
    sm_rate = math.nan
    if not args.no_smoother:
        smooth(log.iloc[:3000], veh, q_loss_grid=None)
        t0 = time.perf_counter()
        sm = smooth(log, veh)
        t_sm = time.perf_counter() - t0
        sm_rate = n / t_sm
        print(f"smoother: {n} samples in {t_sm:.2f} s = {sm_rate:,.0f} samples/s "
              f"({sm.settings['windows']} windows, grid {sm.settings['h_s']} s, "
              f"{len(sm.log_likelihood)} likelihood grids, readings {sm.settings['readings']})")
    base = _baseline(args.baseline_samples)
    print(f"interpreted (NUMBA_DISABLE_JIT=1), {args.baseline_samples} samples: "
          f"{base:,.0f} samples/s")
    print(f"load after: {Path('/proc/loadavg').read_text().strip()}")
    print(f"RESULT observer_samples_per_s={obs_rate:.0f} plain_samples_per_s={plain_rate:.0f} "
          f"observer_vs_plain={obs_rate / plain_rate:.2f} smoother_samples_per_s={sm_rate:.0f} "
          f"interpreted_samples_per_s={base:.0f}")


if __name__ == "__main__":
    main()
