"""The paper's observers: TD disturbance observers (29)-(32) and gain observers (43).

Both are continuous-time ODEs integrated over each sample interval with the inputs held,
by RK4 sub-steps no longer than ``h_max`` (the observers are stiff: Table 2's p = 20 gives a
pole near -20 1/s, which forward Euler at a 10 Hz log rate cannot integrate). The simulator
and the offline replay call the same step functions.
"""

from auvlog.observers.gain import gain_gains, gain_observer_step
from auvlog.observers.td import TD_STATE, td_gains, td_observer_step

__all__ = ["TD_STATE", "gain_gains", "gain_observer_step", "td_gains", "td_observer_step"]
