"""Closed-loop RK4 steps per second: compiled kernel vs the same code as plain Python.

SMC with both observers, plant RK4 at 10 ms, control and observers at 100 Hz, the paper's
eq. (53) scenario. The plain baseline runs the identical kernel with NUMBA_DISABLE_JIT=1
in a subprocess, in the same run. Ends with one RESULT line.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "paper-eq53.toml"


def steps_per_second(duration_s: float, repeats: int) -> float:
    from auvlog.scenario import load_scenario
    from auvlog.sim import simulate

    sc = load_scenario(SCENARIO)
    simulate(sc, "smc-dob", duration_s=1.0)  # warm-up (compile or load the cache)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        run = simulate(sc, "smc-dob", duration_s=duration_s)
        best = min(best, time.perf_counter() - t0)
    steps = round(duration_s / sc.dt_s)
    assert len(run.frame) == steps + 1
    return steps / best


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--plain":
        print(steps_per_second(float(sys.argv[2]), 1))
        return
    compiled = steps_per_second(600.0, 5)
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, __file__, "--plain", "5.0"], env=env, check=True,
                         capture_output=True, text=True)
    plain = float(out.stdout.strip().splitlines()[-1])
    ratio = compiled / plain
    print(f"compiled: {compiled:,.0f} closed-loop steps/s "
          f"(600 s of eq. 53 at 10 ms in {60000 / compiled:.3f} s)")
    print(f"plain Python (same kernel, NUMBA_DISABLE_JIT=1): {plain:,.0f} steps/s")
    print(f"ratio: {ratio:.0f}x")
    print(f"RESULT steps_per_s={compiled:.0f} baseline_steps_per_s={plain:.0f} ratio={ratio:.1f}")


if __name__ == "__main__":
    main()
