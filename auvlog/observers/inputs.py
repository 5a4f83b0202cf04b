"""What the offline estimators read from a log: times, motor torque, channel sanity.

Shared by the replay of the paper's observers (:mod:`auvlog.replay`) and the offline
smoother (:mod:`auvlog.observers.smoother`), which both import this module and nothing
imports them from here (one-way layering).

- :func:`check_time`: times finite and strictly increasing (s).
- :func:`gain_inputs` / :func:`motor_torque_rows`: the motor command moment Q_m (N m) per
  row, from the ESC's motor law and the logged commanded thrust T_pd_i, or from the logged
  current / voltage through the DC-motor constants (Q_m = K_t I, K_t = K_e;
  I = (V - K_e 2 pi n) / R_a). The motor law runs the ESC's constants (``[esc]`` of the
  vehicle file, :meth:`auvlog.vehicle.Vehicle.esc_vehicle`), not the plant's.
- :class:`LogSource`: a log in memory or a Parquet file, read a column or a row group at a
  time (the streamed replay and smoother of long logs).
- :func:`check_inputs`: channels that cannot be right (a shaft speed stuck at zero while
  thrust is commanded, a speed whose sign fights the command, a dead supply voltage,
  magnitudes no thruster of this vehicle can reach). Each finding names the channel and the
  thrusters whose estimates it spoils; the estimators mark those untrusted.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
from numba import njit

from auvlog.errors import LogFormatError, MissingChannelError
from auvlog.model.params import D_PROP, K_E, K_Q, K_T, MOTOR_LAW, R_A, ModelArrays, pack
from auvlog.model.thruster import motor_torque
from auvlog.table import iter_row_groups, read_columns
from auvlog.vehicle import Vehicle

TWO_PI = 2.0 * math.pi
T4 = (1, 2, 3, 4)
Q_M_MOTOR_LAW = "motor law from T_pd"
Q_M_MOTOR_CONSTANTS = "voltage/current via motor constants"


class LogSource:
    """A log read a column or a chunk of rows at a time: a frame in memory (one chunk) or a
    Parquet file (one chunk per row group, :func:`auvlog.table.iter_row_groups`), so that a
    long log is never whole in memory. ``t`` (s): the whole log's times."""

    def __init__(self, frame: pd.DataFrame | None = None, *,
                 parquet: tuple[pq.ParquetFile, str] | None = None,
                 t: np.ndarray | None = None) -> None:
        self.frame, self.parquet = frame, parquet
        self.columns = (list(frame.columns) if frame is not None
                        else parquet[0].schema_arrow.names)  # type: ignore[index]
        self.t = self["t"].to_numpy(dtype=float) if t is None else t

    @property
    def head(self) -> pd.DataFrame:
        """An empty frame with the log's columns (for the checks that read names only)."""
        return pd.DataFrame(columns=self.columns, dtype=float)

    def __getitem__(self, name: str) -> pd.Series:
        """The whole column ``name``."""
        if self.frame is not None:
            return self.frame[name]
        return read_columns(*self.parquet, [name])[name]

    def chunks(self, columns: list[str]) -> Iterator[pd.DataFrame]:
        """Those of ``columns`` the log has, a chunk of rows at a time, in order."""
        cols = [c for c in self.columns if c in set(columns)]
        if self.frame is not None:
            yield self.frame[cols]
            return
        yield from iter_row_groups(*self.parquet, cols)


def check_time(t: np.ndarray) -> None:
    """Times must be finite and strictly increasing (s)."""
    if t.size == 0:
        raise LogFormatError("log has no rows", field="t")
    if not np.all(np.isfinite(t)):
        raise LogFormatError("non-finite times", field="t")
    d = np.diff(t)
    if d.size and not np.all(d > 0):
        k = int(np.argmax(d <= 0)) + 1
        raise LogFormatError(f"times must increase strictly (row {k}: t = {t[k]!r} after "
                             f"{t[k - 1]!r})", field="t")


def missing(frame: pd.DataFrame, names: tuple[str, ...] | list[str]) -> list[str]:
    """The names among ``names`` that ``frame`` lacks."""
    return [c for c in names if c not in frame.columns]


def esc_arrays(vehicle: Vehicle) -> ModelArrays:
    """Kernel arrays whose thruster constants are the ESC's (its motor law's C_n, K_1, K_n)."""
    return pack(vehicle.esc_vehicle(), misalignment=False, loss=False)


def gain_inputs(frame: pd.DataFrame, vehicle: Vehicle, arrays: ModelArrays,
                q_m: str = "auto") -> tuple[np.ndarray, np.ndarray, str, list[str]]:
    """The gain observers' thrust input, parameter array, Q_m source and channels used.

    ``q_m``: "auto" (T_pd if logged, else current, else voltage), "motor-law" or
    "motor-constants". With the motor law the input is T_pd (N), evaluated by
    :func:`auvlog.model.thruster.motor_torque` with ``arrays``; with the motor constants it is
    the thrust that eq. (42) maps to the logged Q_m, and the returned parameter array selects
    eq. (42). Raises :class:`MissingChannelError` naming what is missing.
    """
    n_cols = [f"n_{i}" for i in T4]
    tpd = [f"T_pd_{i}" for i in T4]
    cur = [f"I_{i}" for i in T4]
    volt = [f"V_{i}" for i in T4]
    miss_n = missing(frame, n_cols)
    if miss_n:
        raise MissingChannelError(
            f"missing channels {', '.join(miss_n)}: the gain observers (eq. 43, thrust loss "
            "loss_hat_i, delivered thrust F_hat_i) need the shaft speeds n_1..n_4; "
            "use --only td to run the disturbance observers alone", field="n")
    have_tpd = not missing(frame, tpd)
    have_cur = not missing(frame, cur)
    have_volt = not missing(frame, volt)
    if q_m == "auto":
        q_m = "motor-law" if have_tpd else "motor-constants"
    if q_m == "motor-law":
        if not have_tpd:
            raise MissingChannelError(
                f"missing channels {', '.join(missing(frame, tpd))}: the gain observers' "
                "motor law (Q_m from commanded thrust) needs T_pd_1..T_pd_4", field="T_pd")
        return (np.ascontiguousarray(frame[tpd].to_numpy(dtype=float)), arrays.P,
                Q_M_MOTOR_LAW, tpd + n_cols)
    if q_m != "motor-constants":
        raise ValueError(f"q_m must be auto, motor-law or motor-constants, got {q_m!r}")
    if not (have_cur or have_volt):
        raise MissingChannelError(
            "missing channels T_pd_1..T_pd_4 and I_1..I_4 and V_1..V_4: the gain observers "
            "(thrust loss) need the motor command moment Q_m, from commanded thrust (motor "
            "law) or from current/voltage (motor constants)", field="T_pd")
    TH = arrays.TH
    nn = frame[n_cols].to_numpy(dtype=float)
    if have_cur:
        # DC motor: Q_m = K_t I, K_t = K_e (SI)
        Q = frame[cur].to_numpy(dtype=float) * TH[K_E]
        used = cur + n_cols
    else:
        # DC motor: I = (V - K_e 2 pi n) / R_a, Q_m = K_t I
        Q = TH[K_E] * (frame[volt].to_numpy(dtype=float) - TH[K_E] * TWO_PI * nn) / TH[R_A]
        used = volt + n_cols
    # drive the kernel through eq. (42): Q_m = D K_Q / K_T * T_equiv
    T_equiv = Q * TH[K_T] / (TH[D_PROP] * TH[K_Q])
    Pg = arrays.P.copy()
    Pg[MOTOR_LAW] = 1.0
    return np.ascontiguousarray(T_equiv), Pg, Q_M_MOTOR_CONSTANTS, used


@njit(cache=True)
def _motor_law_rows(T, Nm, P, TH, out):
    """out[k, i] = motor_torque(T[k, i], Nm[k, i]): the ESC's torque at the measured speed."""
    for k in range(T.shape[0]):
        for i in range(4):
            out[k, i] = motor_torque(T[k, i], Nm[k, i], P, TH, i)


def motor_torque_rows(frame: pd.DataFrame, vehicle: Vehicle, q_m: str = "auto",
                      arrays: ModelArrays | None = None) -> tuple[np.ndarray, str, list[str]]:
    """Motor command moment Q_m (N m) per row and thruster, its source and channels used.

    Motor law: Q_m = motor_torque(T_pd, n) with the ESC's constants (:func:`esc_arrays`) at
    the logged speed, held until the next row (a digital ESC, as the simulator's closed
    loop); motor constants: from current or voltage (module docstring). NaN where a channel
    is missing in a row.
    """
    arrays = arrays or esc_arrays(vehicle)
    T, Pg, source, used = gain_inputs(frame, vehicle, arrays, q_m)
    Nm = np.ascontiguousarray(frame[[f"n_{i}" for i in T4]].to_numpy(dtype=float))
    Q = np.empty_like(T)
    _motor_law_rows(T, Nm, Pg, arrays.TH, Q)
    return Q, source, used


# ----------------------------------------------------------------------------- sanity
@dataclass(frozen=True)
class InputIssue:
    """A channel that cannot be right; ``thrusters`` (1..4) are the estimates it spoils."""

    channel: str
    thrusters: tuple[int, ...]
    message: str

    def __str__(self) -> str:
        who = ", ".join(str(i) for i in self.thrusters)
        return (f"input {self.channel} cannot be right: {self.message}; the loss estimates of "
                f"thruster(s) {who} are not identified")


NAV_LIMITS = {"u": 10.0, "w": 5.0, "q": 5.0, "r": 5.0}
"""|value| no AUV of this class reaches (m/s, rad/s): a unit or mapping error."""
ABSURD_FACTOR = 3.0
"""A thruster channel beyond this multiple of what the vehicle file allows is absurd."""


def input_columns(columns: list[str]) -> list[str]:
    """The columns among ``columns`` that :func:`check_inputs` reads, in their order."""
    return [c for c in columns if c in NAV_LIMITS or _thruster_of(c)]


def _thruster_of(c: str) -> int:
    """1..4 for the thruster channels n_i, T_pd_i, V_i, I_i, else 0."""
    return int(c[-1]) if c[-1:] in "1234" and c[:-1] in ("n_", "T_pd_", "V_", "I_") else 0


@njit(cache=True)
def _scan(x):
    """(finite values, infinite values, max |x| over the finite ones or 0) of ``x``, one pass."""
    fin = inf = 0
    top = 0.0
    for v in x:
        if math.isfinite(v):
            fin += 1
            top = max(top, abs(v))
        elif math.isinf(v):
            inf += 1
    return fin, inf, top


def _p99_above(x: np.ndarray, top: float, limit: float) -> bool:
    """True if the 99th percentile of the finite |x| exceeds ``limit`` (never when their
    maximum ``top`` does not: the percentile is then not computed)."""
    if top <= limit:
        return False
    a = np.abs(x)
    return float(np.percentile(a[np.isfinite(a)], 99)) > limit


def check_inputs(frame: pd.DataFrame | LogSource, vehicle: Vehicle) -> list[InputIssue]:
    """Channels that cannot be right, per thruster (no exception: the estimates say so).

    ``frame`` is read a few columns at a time (a :class:`LogSource`: from disk).

    Over the rows where thruster i is commanded |T_pd_i| >= 0.5 N (the speed loop's
    reference is then |n_r| = sqrt(|T_pd| / C_n) >= 0.76 rev/s for the AUV-R):

    - n_i stuck: median |n_i| below 10 % of the median |n_r|;
    - n_i against the command: sgn(n_i) != sgn(T_pd_i) on more than half of the rows where
      |T_pd_i| >= 1 N and |n_i| > 0.5 |n_r| (a reversed channel or mapping sign; the shaft
      lag makes a few rows disagree after every sign change of the command);
    - V_i dead: median |V_i| below 0.1 V (a DC motor that turns needs K_e 2 pi n volts);

    and over all rows: a channel with no finite value or with infinite values; the 99th
    percentile of |n_i| above ABSURD_FACTOR x the speed of the
    thrust limit, sqrt(max_thrust / C_n); |T_pd_i| above ABSURD_FACTOR x the thrust limit;
    |I_i| above ABSURD_FACTOR x the current of the largest motor-law torque; |u|, |w|, |q|,
    |r| beyond :data:`NAV_LIMITS` (these spoil every thruster's estimate).
    """
    th, mo = vehicle.thrusters, vehicle.motor
    esc = vehicle.esc_constants()
    checked = input_columns(list(frame.columns))
    basic: dict[str, InputIssue] = {}
    out: list[InputIssue] = []
    top: dict[str, float] = {}

    def read(names: list[str]) -> dict[str, np.ndarray]:
        # a few columns at a time (a long log's 20 input columns are never whole at once)
        col = {}
        for c in (c for c in names if c in checked):
            i = _thruster_of(c)
            x = col[c] = frame[c].to_numpy(dtype=float)
            fin, inf, top[c] = _scan(x)
            who = (i,) if i else T4
            if x.size and not fin:
                basic[c] = InputIssue(c, who, "it has no finite value")
            elif inf:
                basic[c] = InputIssue(c, who, f"{inf} infinite values")
        return col

    for c, lim in NAV_LIMITS.items():
        col = read([c])
        if c in col and _p99_above(col[c], top[c], lim):
            out.append(InputIssue(c, T4, f"|{c}| reaches {top[c]:.3g} (SI), beyond {lim:g}"))
    for i in T4:
        k = i - 1
        n_lim = math.sqrt(th.max_thrust_N[k] / th.C_n[k])
        n_col, v_col, i_col, t_col = f"n_{i}", f"V_{i}", f"I_{i}", f"T_pd_{i}"
        col = read([n_col, t_col, v_col, i_col])
        cmd = np.abs(col[t_col]) >= 0.5 if t_col in col else None
        if n_col in col:
            n = col[n_col]
            if _p99_above(n, top[n_col], ABSURD_FACTOR * n_lim):
                out.append(InputIssue(n_col, (i,), f"|n| reaches {top[n_col]:.3g}"
                                      f" rev/s, more than {ABSURD_FACTOR:g} x the "
                                      f"{n_lim:.3g} rev/s of the thrust limit (rpm read as rev/s?)"))
            use = None if cmd is None else cmd & np.isfinite(n)
            if use is not None and use.sum() >= 10:
                T = col[t_col][use]
                n_r = np.sqrt(np.abs(T) / esc.C_n[k])
                nu = n[use]
                if float(np.median(np.abs(nu))) < 0.1 * float(np.median(n_r)):
                    out.append(InputIssue(n_col, (i,), f"median |n| {float(np.median(np.abs(nu))):.3g}"
                                          f" rev/s while thrust is commanded (median speed "
                                          f"reference {float(np.median(n_r)):.3g} rev/s)"))
                else:
                    firm = (np.abs(nu) > 0.5 * n_r) & (np.abs(T) >= 1.0)
                    if firm.sum() >= 10:
                        wrong = float(np.mean(np.sign(nu[firm]) != np.sign(T[firm])))
                        if wrong > 0.5:
                            out.append(InputIssue(n_col, (i,), f"its sign is against T_pd on "
                                                  f"{100 * wrong:.0f} % of the commanded rows"))
        if t_col in col and top[t_col] > ABSURD_FACTOR * th.max_thrust_N[k]:
            out.append(InputIssue(t_col, (i,), f"|T_pd| reaches {top[t_col]:.3g} N, "
                                  f"more than {ABSURD_FACTOR:g} x the thrust limit "
                                  f"{th.max_thrust_N[k]:g} N"))
        if v_col in col and cmd is not None and cmd.sum() >= 10:
            V = col[v_col][cmd]
            V = V[np.isfinite(V)]
            if V.size >= 10 and float(np.median(np.abs(V))) < 0.1:
                out.append(InputIssue(v_col, (i,), f"median |V| {float(np.median(np.abs(V))):.3g}"
                                      " V while thrust is commanded"))
        if i_col in col:
            q_max = (th.torque_limit_Nm[k] if th.torque_limit_Nm[k] > 0 else
                     esc.K_1[k] * n_lim**2 + TWO_PI * esc.K_n[k] * n_lim + th.k_speed[k] * n_lim)
            i_max = q_max / mo.K_e_Vs_rad[k]
            if _p99_above(col[i_col], top[i_col], ABSURD_FACTOR * i_max):
                out.append(InputIssue(i_col, (i,), f"|I| reaches {top[i_col]:.3g} A, more "
                                      f"than {ABSURD_FACTOR:g} x the {i_max:.3g} A of the largest "
                                      "motor-law torque"))
        del col
    return [basic[c] for c in checked if c in basic] + out


# ----------------------------------------------------------------------------- truth
LOSS_TRUTH_DEFICIT = "deficit vs the file's C_n: C_n n_true|n_true| - F_i"
LOSS_TRUTH_LOSS = "loss_true_i (equals the deficit only where the file's C_n is the plant's)"


def loss_truth(frame: pd.DataFrame, vehicle: Vehicle, i: int) -> tuple[np.ndarray | None, str]:
    """Truth of the loss estimand of thruster ``i`` (1..4) where a log carries truth.

    The loss the estimators report is Delta_T of eq. (38) relative to the vehicle file's
    C_n, the thrust deficit C_n n|n| - F_i (N). Its truth is C_n n_true|n_true| - F_i when
    the log carries the true shaft speed ``n_true_i`` and the delivered thrust ``F_i``
    (robustness-harness truth); otherwise ``loss_true_i`` (simulator runs on the file's
    own constants, where the two agree); None without truth.
    """
    n_col, f_col, l_col = f"n_true_{i}", f"F_{i}", f"loss_true_{i}"
    if n_col in frame.columns and f_col in frame.columns:
        n = frame[n_col].to_numpy(dtype=float)
        return (vehicle.thrusters.C_n[i - 1] * n * np.abs(n)
                - frame[f_col].to_numpy(dtype=float)), LOSS_TRUTH_DEFICIT
    if l_col in frame.columns:
        return frame[l_col].to_numpy(dtype=float), LOSS_TRUTH_LOSS
    return None, ""
