"""Offline thrust-loss smoother: forward extended Kalman filter + RTS backward pass.

State (49), on a uniform grid of step ``h`` (bins of the log, default 0.1 s)::

    x = [u, w, q, r, n_1..n_4, Delta_1..Delta_4, l_1..l_4, c_1..c_4, b_Q1..b_Q4,
         dH (rows X, Z, M, N x thrusters 1..4), b_X, b_Z, b_M, b_N, k_1..k_4, 1]

(m/s, rad/s, rev/s, N, N, -, N m, -, N / N m, -, -). What the smoother estimates is the
paper's thrust loss Delta_T of eqs. (38), (9) *relative to the vehicle file's C_n*: the
deficit D_i = C_n n_i|n_i| - F_i between the thrust the file predicts and the thrust
delivered. On a real vehicle that deficit is the loss plus any error of the file's C_n
(and of the allocation column's scale): to the vehicle's motion and to the shaft a C_n
error and a loss proportional to thrust are the same thing, so no lake log separates them
(docs/replay.md, section 2). It is an instantaneous and a lagged thrust-proportional part
plus the first-order process (39)::

    D_i = c_i g_i + k_i l_i + Delta_i,    F_i = g_i - D_i,    g_i = C_n n_i|n_i|

with l_i the thrust through (39)'s lag, dl_i/dt = (g_i - l_i) / tau_i, c_i (a C_n error; a
slow random walk) and k_i (a loss that follows thrust, constant) the two scales, estimated
together (dual reading) or with k_i held at 0 (instantaneous reading). The continuous
model couples

- the vehicle dynamics (4) in surge, heave, pitch and yaw (nominal terms from
  ``free_accel``), driven by F through the allocation H_a + dH (eq. 10; H_a the file's
  H_Delta, eqs. 7-8; dH the unknown error of the file's misalignment, constant, with the
  prior covariance that misalignment angles and offsets of ``SmootherPrior`` give through
  the Jacobian of eqs. 7-8), plus optional random-walk wrench biases b;
- each shaft (41) with the ESC's motor law on the *state* speed, saturated:
  Q_m = clip(A - k_speed n, +-Q_lim), A = K_1e n_r|n_r| + 2 pi K_ne n_r + k_speed n_r
  (the ESC's constants, ``[esc]``; zero slope while clipped), plus a random-walk torque
  bias b_Q (the plant's K_1, K_n, J_m and the ESC's own speed sensor differ from the
  file's)::

      2 pi J_m dn_i/dt = Q_m,i + b_Q,i - K_1 n_i|n_i| - K_2 Delta_i - 2 pi K_n n_i

- dDelta_i/dt = -Delta_i / tau_i + w_i (39).

v and theta enter (4) as measured (exogenous) values. Measurements: bin means of u, w, q,
r, n_1..n_4 (whichever are logged). The trailing constant state 1 carries the affine part
of the linearized transition, so the linear RTS recursion reproduces the EKF predicted
means exactly (its row/column of P stay zero).

Noise from the data: measurement variances from the white-noise floor of each channel on
the grid; each shaft's torque noise and torque-bias walk by maximum likelihood of a
shaft-only filter's innovations; the model error of each equation of (4), the loss noise
q_Delta (per group, then per thruster) and the walk of c_i by maximum likelihood of the
full filter's innovations (the mains from the u and r channels, the verticals from w and
q). The readings (instantaneous, dual, the file's allocation exact) are averaged by their
marginal likelihoods; the allocation entries a reading holds at the file's values (the
verticals' columns of the heave and pitch rows) carry their prior into the band; each thruster gets a verdict
(inputs, prior-data conflict, grid edges, NIS, signal to band) before it is trusted; a
conflict is re-judged on a second pass (the mains' own-axis allocation entries held,
their prior in the band). One not trusted gets a band covering zero and
the data's estimate, and reports the prior (no deficit) unless its estimate is resolved
from zero without a conflict or a bad input, when it reports the data's estimate.
The covariance is kept for the active states only (prior variance or noise; docs/replay.md).

Modules: :mod:`.model` (state layout, noise and prior, the continuous model and its
discretization), :mod:`.grid` (the log on the grid, the ESC's torque input, windows),
:mod:`.kalman` (forward EKF, RTS), :mod:`.noise` (noise by maximum likelihood),
:mod:`.verdict` (per-thruster verdict), :mod:`.pipeline` (:func:`smooth`).
"""

from auvlog.observers.smoother.grid import _esc_inputs, _make_grid, noise_floor
from auvlog.observers.smoother.kalman import _forward, ekf_forward, rts_backward
from auvlog.observers.smoother.model import (
    NX,
    SmootherNoise,
    SmootherPrior,
    _Model,
    allocation_prior,
)
from auvlog.observers.smoother.noise import shaft_loglik
from auvlog.observers.smoother.pipeline import SmootherResult, required_channels, smooth
from auvlog.observers.smoother.verdict import Observability

__all__ = [
    "NX",
    "Observability",
    "SmootherNoise",
    "SmootherPrior",
    "SmootherResult",
    "_Model",
    "_esc_inputs",
    "_forward",
    "_make_grid",
    "allocation_prior",
    "ekf_forward",
    "noise_floor",
    "required_channels",
    "rts_backward",
    "shaft_loglik",
    "smooth",
]
