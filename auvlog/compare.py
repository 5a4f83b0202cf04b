"""The paper's comparison (Tables 3-6): ITAE of each controller on one scenario."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from auvlog.metrics import itae_table
from auvlog.scenario import Scenario, load_scenario
from auvlog.sim import resolve_vehicle, simulate
from auvlog.vehicle import Vehicle

RUNS = {
    "smc_nominal": ("smc", False),
    "smc": ("smc", True),
    "ssc": ("ssc", True),
    "smc_dob": ("smc-dob", True),
}
"""Run name -> (controller, uncertainty): SMC without uncertainty, then all three with it."""


def compare(
    scenario: Scenario | str | Path,
    *,
    vehicle: Vehicle | str | Path | None = None,
    duration_s: float | None = None,
    degrees: bool = False,
    noise: bool = False,
) -> dict[str, Any]:
    """ITAE (eq. 54) of u, psi, theta, z for every run in :data:`RUNS`.

    Returns ``{"duration_s", "units": "si"|"deg", "itae": {run: {"u", "psi", "theta", "z"}},
    "scenario", "control_law"}``. Units: u in m/s s^2, z in m s^2, angles rad s^2 (deg s^2).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    veh = resolve_vehicle(sc, vehicle)
    table: dict[str, dict[str, float]] = {}
    meta: dict[str, Any] = {}
    for name, (controller, unc) in RUNS.items():
        run = simulate(sc, controller, vehicle=veh, uncertainty=unc, duration_s=duration_s,
                       noise=noise)
        table[name] = itae_table(run.frame, degrees=degrees)
        meta = run.metadata
    return {
        "scenario": sc.name,
        "duration_s": meta["duration_s"],
        "units": "deg" if degrees else "si",
        "control_law": meta["control_law"],
        "itae": table,
    }
