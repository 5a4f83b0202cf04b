"""Set-point rows the controllers read: values and their first two time derivatives."""

SETPOINT_COLUMNS = (
    "u_d", "du_d",
    "psi_d", "dpsi_d", "ddpsi_d",
    "z_d", "dz_d", "ddz_d",
    "theta_d", "dtheta_d", "ddtheta_d",
)
"""Units: m/s, m/s^2, rad, rad/s, rad/s^2, m, m/s, m/s^2, rad, rad/s, rad/s^2."""
