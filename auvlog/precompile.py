"""Compile every numba kernel the commands use, ahead of their first use (``make install``).

The kernels compile on first use otherwise (about two minutes of CPU over all commands, once:
:mod:`auvlog.jit` says where they are cached). This module sits above every other (it runs
ingest, replay, fit and the simulator), so nothing imports it.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


def _compile_closed_loop() -> None:
    """The closed loop's kernels (simulate, compare, report reruns, campaigns)."""
    from auvlog.sim import simulate
    from auvlog.sim.runner import simulate_itae
    from auvlog.vehicle import REPO_ROOT, load_vehicle

    scenario = REPO_ROOT / "scenarios" / "field-test-1.toml"
    for controller in ("smc", "ssc", "smc-dob"):
        simulate(scenario, controller, duration_s=1.0, noise=controller == "smc-dob")
    simulate_itae(scenario, "smc-dob", [load_vehicle(None)] * 2, duration_s=1.0)


def compile_kernels(progress: Callable[[str], None] | None = None) -> None:
    """Compile every kernel the commands use into the cache (or load it from there), by
    running each step on the first 30 s of the bundled sample logs: about two minutes of
    CPU once, on two processes (the closed loop in the second), after which the first
    ``simulate``, ``replay`` or ``fit`` of a new install starts in seconds. ``make
    install`` runs it; ``progress`` gets a line per step."""
    import multiprocessing
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    import numpy as np

    from auvlog.fit.thruster import fit_thruster
    from auvlog.harness import draw, tank_series
    from auvlog.ingest import ingest
    from auvlog.replay import replay
    from auvlog.sim.rerun import detect_steps
    from auvlog.synth import bollard_sweep
    from auvlog.synth_writers import write_multirate_mcap
    from auvlog.vehicle import REPO_ROOT, load_vehicle

    say = progress or (lambda _msg: None)
    logs = REPO_ROOT / "sample_logs"
    vehicle = load_vehicle(None)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        say("closed loop (simulate, compare, campaign), in a second process")
        closed_loop = pool.submit(_compile_closed_loop)
        say("ingest (CSV, MCAP)")
        log = ingest(logs / "field-test-1.csv", mapping=logs / "field-test-1.map.toml").frame
        log = log[log["t"] < log["t"].iloc[0] + 30.0]
        with tempfile.TemporaryDirectory() as d:
            mcap, mcap_map = write_multirate_mcap(log, Path(d) / "log.mcap",
                                                  "2026-01-01T00:00:00Z")
            ingest(mcap, mapping=mcap_map)
        say("replay (observers, smoother, misalignment map)")
        replay(log, vehicle, smoother=True)
        say("fit (thruster, tank)")
        fit_thruster(log, vehicle)
        tank_series(draw(0), hold_s=2.0)
        say("report (set-point steps), synth (bollard sweep)")
        detect_steps(log["t"].to_numpy(), log["psi_d"].to_numpy(), tol=0.01, angle=True)
        bollard_sweep(vehicle, thrusts_N=np.array([-1.0, 1.0]))
        closed_loop.result()
