"""Controllers: sliding mode (13)-(22), S-plane, and sliding mode with the dual observer.

Each is a compiled function of the measurement, the set-point row and the controller
state that writes the commanded generalized force [X, Y, Z, M, N] (Y is always 0: the
vehicle has no sway actuator). ``CONTROLLERS`` maps CLI names to kernel ids.
"""

from auvlog.controllers.setpoints import SETPOINT_COLUMNS

CONTROLLERS = {"smc": 0, "ssc": 1, "smc-dob": 2}
"""smc: plain sliding mode; ssc: S-plane; smc-dob: sliding mode with TD + gain observers."""

__all__ = ["CONTROLLERS", "SETPOINT_COLUMNS"]
