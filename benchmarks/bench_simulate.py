"""Closed-loop plant steps per second: the compiled kernel vs the same code as plain Python.

The paper's eq. (53) scenario, 600 s: SMC with both observers (smc-dob), plant RK4 at 10 ms,
control and observers at 100 Hz (60,000 plant steps a run). Measured, medians of several
runs in this process:

* ``steps_per_s``: ``simulate`` end to end (frame of one row per tick), wall clock;
  ``cpu_steps_per_s`` the same runs in process CPU time (less sensitive to a loaded machine);
* ``log1hz_steps_per_s``: ``simulate(..., log_rate_hz=1)``, the kernel with a decimated log;
* ``batched_steps_per_s``: ``simulate_itae`` over ``DRAWS`` plant draws on one thread (and
  ``batched_cpu_steps_per_s`` in CPU time), ``batched_par_steps_per_s`` on all of numba's
  threads (prange over draws).

The baseline runs the identical kernel with NUMBA_DISABLE_JIT=1 in a subprocess, in the
same run. ``--against REV`` also times ``simulate`` of the git revision REV (its ``auvlog/``,
``scenarios/`` and ``vehicles/`` exported to a temporary directory, run in a subprocess,
interleaved with this tree's runs): ``against_steps_per_s`` and ``speedup`` (CPU time), and
the same for ``simulate_itae`` of ``DRAWS`` draws on one thread: ``against_batched_cpu_steps_per_s``
and ``batched_speedup``.
Ends with one RESULT line, with the 1-minute load average.
"""

from __future__ import annotations

import io
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "scenarios" / "paper-eq53.toml"
DURATION_S = 600.0
DRAWS = 8


def timed(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall and CPU seconds of ``fn()`` over ``repeats`` calls."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def plain_steps_per_second(duration_s: float) -> float:
    from auvlog.sim import simulate

    t0 = time.perf_counter()
    run = simulate(SCENARIO, "smc-dob", duration_s=duration_s)
    assert len(run.frame) == round(duration_s / 0.01) + 1
    return round(duration_s / 0.01) / (time.perf_counter() - t0)


def plants(root: Path) -> list:
    """``DRAWS`` true vehicles: the AUV-R of tree ``root`` with C_n from 0.9x up, 2 % a draw."""
    from auvlog.vehicle import load_vehicle

    veh = load_vehicle(root / "vehicles" / "auv-r.toml")
    return [veh.with_values(thrusters={"C_n": tuple((0.9 + 0.02 * d) * c for c in veh.thrusters.C_n)})
            for d in range(DRAWS)]


def run_steps_per_second(repeats: int) -> tuple[float, float, float]:
    """Wall and CPU steps/s of ``simulate`` (600 s, smc-dob) and CPU steps/s of
    ``simulate_itae`` over ``DRAWS`` draws on one thread, with whatever auvlog imports, on the
    scenario beside that auvlog (a scenario's vehicle must be in its tree)."""
    import numba

    import auvlog
    from auvlog.sim import simulate, simulate_itae

    root = Path(auvlog.__file__).resolve().parents[1]
    scenario = root / "scenarios" / SCENARIO.name
    draws = plants(root)
    numba.set_num_threads(1)
    simulate(scenario, "smc-dob", duration_s=1.0)
    simulate_itae(scenario, "smc-dob", draws[:1], duration_s=1.0)
    wall, cpu = timed(lambda: simulate(scenario, "smc-dob", duration_s=DURATION_S), repeats)
    _, cpu_b = timed(lambda: simulate_itae(scenario, "smc-dob", draws, duration_s=DURATION_S), 2)
    steps = round(DURATION_S / 0.01)
    return steps / wall, steps / cpu, DRAWS * steps / cpu_b


def against(rev: str, rounds: int = 3) -> tuple[float, float, float, float]:
    """CPU steps/s of ``simulate`` of revision ``rev`` and of this tree, then of their
    ``simulate_itae``, in interleaved subprocesses (medians)."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, "auvlog", "scenarios",
                                  "vehicles"], check=True, capture_output=True).stdout
        with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
            tar.extractall(tmp, filter="data")
        theirs, ours = [], []
        for _ in range(rounds):
            for path, acc in ((tmp, theirs), (str(REPO), ours)):
                env = {**os.environ, "PYTHONPATH": path}
                out = subprocess.run([sys.executable, __file__, "--steps"], env=env, check=True,
                                     capture_output=True, text=True, cwd=tmp)
                acc.append([float(x) for x in out.stdout.split()[-2:]])
    (th, th_b), (us, us_b) = ([statistics.median(c) for c in zip(*a, strict=True)]
                              for a in (theirs, ours))
    return th, us, th_b, us_b


def main() -> None:
    if len(sys.argv) > 2 and sys.argv[1] == "--plain":
        print(plain_steps_per_second(float(sys.argv[2])))
        return
    if len(sys.argv) > 1 and sys.argv[1] == "--steps":
        print(*run_steps_per_second(5))
        return
    import numba

    from auvlog.sim import simulate, simulate_itae
    from auvlog.sim.scenario import load_scenario

    sc = load_scenario(SCENARIO)
    steps = round(DURATION_S / sc.dt_s)
    draws = plants(REPO)
    simulate(sc, "smc-dob", duration_s=1.0)  # warm-up (compile or load the cache)
    simulate_itae(sc, "smc-dob", draws[:1], duration_s=1.0)
    run = simulate(sc, "smc-dob", duration_s=DURATION_S)
    assert len(run.frame) == steps + 1 and run.metadata["lost_control_at_s"] is None
    wall, cpu = timed(lambda: simulate(sc, "smc-dob", duration_s=DURATION_S), 7)
    wall_1hz, _ = timed(lambda: simulate(sc, "smc-dob", duration_s=DURATION_S, log_rate_hz=1.0), 7)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    wall_b1, cpu_b1 = timed(lambda: simulate_itae(sc, "smc-dob", draws, duration_s=DURATION_S), 3)
    numba.set_num_threads(threads)
    wall_bn, _ = timed(lambda: simulate_itae(sc, "smc-dob", draws, duration_s=DURATION_S), 3)

    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, __file__, "--plain", "3.0"], env=env, check=True,
                         capture_output=True, text=True)
    plain = float(out.stdout.strip().splitlines()[-1])
    load1 = os.getloadavg()[0]
    compiled = steps / wall
    batched_1, batched_n = DRAWS * steps / wall_b1, DRAWS * steps / wall_bn
    print(f"simulate, 600 s of eq. 53 (smc-dob): {compiled:,.0f} steps/s wall "
          f"({wall:.3f} s a run), {steps / cpu:,.0f} steps/s CPU")
    print(f"simulate, log at 1 Hz: {steps / wall_1hz:,.0f} steps/s wall")
    print(f"simulate_itae, {DRAWS} draws: {batched_1:,.0f} steps/s on 1 thread "
          f"({DRAWS * steps / cpu_b1:,.0f} CPU), "
          f"{batched_n:,.0f} on {threads} ({wall_bn / DRAWS:.3f} s a draw)")
    print(f"plain Python (same kernel, NUMBA_DISABLE_JIT=1): {plain:,.0f} steps/s")
    print(f"load average (1 min): {load1:.2f} on {os.cpu_count()} cores")
    extra = ""
    if len(sys.argv) > 2 and sys.argv[1] == "--against":
        theirs, ours, theirs_b, ours_b = against(sys.argv[2])
        print(f"revision {sys.argv[2]}: {theirs:,.0f} steps/s CPU; this tree {ours:,.0f} "
              f"(interleaved subprocesses): {ours / theirs:.2f}x; simulate_itae on 1 thread "
              f"{theirs_b:,.0f} -> {ours_b:,.0f} CPU: {ours_b / theirs_b:.2f}x")
        extra = (f" against={sys.argv[2]} against_steps_per_s={theirs:.0f} speedup={ours / theirs:.2f}"
                 f" against_batched_cpu_steps_per_s={theirs_b:.0f}"
                 f" batched_speedup={ours_b / theirs_b:.2f}")
    print(f"RESULT steps_per_s={compiled:.0f} baseline_steps_per_s={plain:.0f} "
          f"ratio={compiled / plain:.1f} cpu_steps_per_s={steps / cpu:.0f} "
          f"log1hz_steps_per_s={steps / wall_1hz:.0f} batched_steps_per_s={batched_1:.0f} "
          f"batched_cpu_steps_per_s={DRAWS * steps / cpu_b1:.0f} "
          f"batched_par_steps_per_s={batched_n:.0f} threads={threads} load1={load1:.2f}{extra}")


if __name__ == "__main__":
    main()
