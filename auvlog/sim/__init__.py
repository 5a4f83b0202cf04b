"""Closed-loop simulation: the paper's controllers on the 5-DOF model (eq. 53).

``closed_loop`` is the compiled loop (plant RK4, controllers, observers), ``scenario`` reads
the set-points and settings of a run, ``runner`` runs one scenario (:func:`simulate`) or a
batch of plants for their ITAE (:func:`simulate_itae`), ``compare`` reproduces the paper's
tables, ``rerun`` reruns the controllers on a logged mission's own set-points.

>>> res = simulate("scenarios/paper-eq53.toml", "smc-dob")   # doctest: +SKIP
>>> res.frame[["t", "u", "u_d"]].tail()                       # doctest: +SKIP
"""

from auvlog.sim.runner import UNITS, ItaeBatch, SimResult, resolve_vehicle, simulate, simulate_itae

__all__ = ["UNITS", "ItaeBatch", "SimResult", "resolve_vehicle", "simulate", "simulate_itae"]
