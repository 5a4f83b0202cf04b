"""Identification of thruster constants from tank tests and lake logs."""

from auvlog.fit.thrust_curve import ThrustCurveFit, fit_thrust_curve, fits_to_json

__all__ = ["ThrustCurveFit", "fit_thrust_curve", "fits_to_json"]
