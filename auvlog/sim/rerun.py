"""Rerun the controllers in simulation on a mission's own set-points.

A log records what the vehicle was asked to do (set-point channels ``u_d``, ``psi_d``,
``z_d``, ``theta_d``) and how it started. :func:`scenario_from_log` turns that into a
:class:`~auvlog.sim.scenario.Scenario` (each set-point a sequence of held steps, detected from
the log; the initial state from the log's first valid samples); :func:`rerun` simulates
smc, ssc and smc-dob on it with a vehicle (typically the fitted one, after the
plausibility gate of :mod:`auvlog.plausibility`) with the vehicle's thrust and torque limits,
and :func:`itae_comparison` scores the log and every rerun with ITAE (eq. 54) per set-point
segment and over the whole mission.

Times are s since the log start, set-points SI (m/s, rad, m, rad). ITAE per segment counts
time from the segment's start, so every step is judged as a response of its own; the
overall ITAE counts time from the log start (eq. 54 as printed). Over a log with gaps the
ITAE is taken over the finite samples and its coverage is given beside it; a rerun that
lost control has no ITAE for the segments it did not finish, nor overall.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numba import njit

from auvlog.angles import wrap_angle, wrap_angles
from auvlog.errors import MissingChannelError
from auvlog.metrics import ANGLES, TRACKED, gap_threshold_s, itae_over_finite, tracking_errors
from auvlog.sim.runner import SimResult, simulate
from auvlog.sim.scenario import INITIAL, SETPOINTS, Scenario, Setpoint
from auvlog.vehicle import Vehicle, load_vehicle

CONTROLLER_NAMES = ("smc", "ssc", "smc-dob")

STEP_TOLERANCE = {"u_d": 0.02, "psi_d": math.radians(1.0), "z_d": 0.05, "theta_d": math.radians(0.5)}
"""Smallest change (m/s, rad, m, rad) that counts as a new set-point step."""

MIN_HOLD_S = 1.0
"""A change held for less than this (s) is merged into the next step (glitch, not a step)."""

MEASURED_OF = {v: k for k, v in TRACKED.items()}
"""Set-point column -> the tracked channel."""


@dataclass(frozen=True)
class Segment:
    """One set-point step: held from ``start_s`` to ``end_s`` (s since the log start)."""

    index: int
    start_s: float
    end_s: float
    values: dict[str, float]  # set-point column -> held value (SI)

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


@dataclass(frozen=True)
class LogScenario:
    """A scenario rebuilt from a log, and what had to be assumed to build it."""

    scenario: Scenario
    segments: list[Segment]
    notes: list[str] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)  # set-point -> "log" | assumption


@njit(cache=True)
def _changes(x, tol, angle):
    """Indices where ``x`` moves more than ``tol`` from the value held since the last one
    (wrapped when ``angle``); the first sample starts the first step."""
    out = np.empty(x.size, np.int64)
    out[0], m, held = 0, 1, x[0]
    for k in range(1, x.size):
        d = wrap_angle(x[k] - held) if angle else x[k] - held
        if abs(d) > tol:
            out[m], m, held = k, m + 1, x[k]
    return out[:m]


def detect_steps(t: np.ndarray, x: np.ndarray, *, tol: float, angle: bool = False,
                 min_hold_s: float = MIN_HOLD_S) -> list[tuple[float, float]]:
    """Held steps ``[(t_start, value), ...]`` of a set-point series (times as in ``t``, s).

    A new step starts where the value moves more than ``tol`` from the held one (angles
    compared wrapped) and stays there ``min_hold_s``; its value is the median over the step.
    NaN samples (gaps) are skipped and hold the previous value. Raises ``ValueError`` for a
    series without any finite sample.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    ok = np.isfinite(x) & np.isfinite(t)
    if not ok.any():
        raise ValueError("no finite samples")
    tt, xx = t[ok], x[ok]
    starts = _changes(xx, tol, angle).tolist()
    # A change held shorter than min_hold_s is a glitch: it joins the step before it.
    kept: list[int] = []
    for j, s in enumerate(starts):
        end_t = tt[starts[j + 1]] if j + 1 < len(starts) else tt[-1] + min_hold_s
        if end_t - tt[s] >= min_hold_s or not kept:
            kept.append(s)
    steps: list[tuple[float, float]] = []
    for j, s in enumerate(kept):
        e = kept[j + 1] if j + 1 < len(kept) else len(xx)
        seg = xx[s:e]
        if angle:
            ref = seg[0]
            v = float(wrap_angles(ref + np.median(wrap_angles(seg - ref))))
        else:
            v = float(np.median(seg))
        if steps and abs(float(wrap_angles(v - steps[-1][1]) if angle else v - steps[-1][1])) <= tol:
            continue  # a glitch merged away leaves two equal neighbours
        steps.append((float(tt[s]), v))
    return steps


def _first_finite(frame: pd.DataFrame, col: str) -> float | None:
    x = frame[col].to_numpy(dtype=float)
    ok = np.flatnonzero(np.isfinite(x))
    return float(x[ok[0]]) if len(ok) else None


def scenario_from_log(
    frame: pd.DataFrame,
    *,
    name: str = "rerun",
    uncertainty: bool = True,
    dt_s: float = 0.01,
    control_rate_hz: float = 100.0,
    saturation: bool = True,
    first: Mapping[str, float | None] | None = None,
) -> LogScenario:
    """Rebuild the mission's scenario from a canonical log frame.

    Set-points: every present set-point column becomes held steps (:func:`detect_steps`).
    A missing one is assumed: ``theta_d`` = 0; ``u_d``, ``z_d``, ``psi_d`` held at the median
    of the measured channel (said in ``notes``). Initial state: the first finite sample of
    u, v, w, q, r, x, y, z, theta, psi (0 where absent); thrusters start stopped.
    ``uncertainty`` switches the plant's misalignment and thrust loss (the vehicle's) on;
    ``saturation`` clips every thrust command at the vehicle's ``max_thrust_N``, as the real
    thrusters do (a torque limit, ``torque_limit_Nm`` > 0, always applies).
    Raises :class:`MissingChannelError` if the frame has no time or fewer than 2 rows.
    """
    if "t" not in frame or len(frame) < 2:
        raise MissingChannelError("a log needs a time column 't' and at least 2 rows", field="t")
    t = frame["t"].to_numpy(dtype=float)
    t0 = float(np.nanmin(t))
    duration = float(np.nanmax(t) - t0)
    if not duration > 0:
        raise MissingChannelError("the log spans no time", field="t")
    setpoints: dict[str, Setpoint] = {}
    sources: dict[str, str] = {}
    notes: list[str] = []
    for sp in SETPOINTS:
        angle = sp in ("psi_d", "theta_d")
        x = frame[sp].to_numpy(dtype=float) if sp in frame else None
        if x is not None and np.isfinite(x).any():
            steps = detect_steps(t - t0, x, tol=STEP_TOLERANCE[sp], angle=angle)
            steps[0] = (0.0, steps[0][1])
            setpoints[sp] = Setpoint(value=steps[0][1], steps=tuple(steps))
            sources[sp] = "log"
            continue
        meas = MEASURED_OF[sp]
        if sp == "theta_d" or meas not in frame or not np.isfinite(frame[meas]).any():
            value = 0.0
            sources[sp] = "assumed 0 (not in the log)"
        else:
            m = frame[meas].to_numpy(dtype=float)
            m = m[np.isfinite(m)]
            value = float(wrap_angles(np.angle(np.mean(np.exp(1j * m))))) if angle else float(np.median(m))
            sources[sp] = f"assumed: median of measured {meas} (not in the log)"
        notes.append(f"set-point {sp} is not in the log: {sources[sp]}")
        setpoints[sp] = Setpoint(value=value)
    if first is None:
        first = {s: _first_finite(frame, s) for s in INITIAL if s in frame}
    initial = {s: 0.0 if (v := first.get(s)) is None else v for s in INITIAL}
    missing_init = [s for s in INITIAL if s not in first]
    if missing_init:
        notes.append("initial state not in the log, started at 0: " + ", ".join(missing_init))
    sc = Scenario(
        name=name,
        description="rebuilt from a log's set-points",
        duration_s=duration,
        dt_s=dt_s,
        control_rate_hz=control_rate_hz,
        uncertainty=uncertainty,
        saturation=saturation,
        initial=initial,
        setpoints=setpoints,
        source="<log>",
    )
    return LogScenario(scenario=sc, segments=segments_of(sc), notes=notes, sources=sources)


def segments_of(scenario: Scenario) -> list[Segment]:
    """Set-point segments: a new one wherever any set-point steps."""
    edges = {0.0}
    for sp in scenario.setpoints.values():
        edges.update(float(s[0]) for s in sp.steps if 0.0 <= s[0] < scenario.duration_s)
    times = sorted(edges)
    out = []
    for k, start in enumerate(times):
        end = times[k + 1] if k + 1 < len(times) else scenario.duration_s
        mid = np.array([start + 1e-9])
        values = {name: float(sp.evaluate(mid)[0][0]) for name, sp in scenario.setpoints.items()}
        out.append(Segment(index=k + 1, start_s=start, end_s=end, values=values))
    return out


def rerun(
    frame: pd.DataFrame,
    vehicle: Vehicle | str | None = None,
    controllers: Sequence[str] = CONTROLLER_NAMES,
    *,
    scenario: LogScenario | None = None,
    uncertainty: bool = True,
    progress: Callable[[str], None] | None = None,
    max_rows: int | None = None,
    columns: Sequence[str] | None = None,
) -> dict[str, SimResult]:
    """Simulate each controller on the log's set-points: ``{controller: SimResult}``.

    ``vehicle`` is the plant and the controllers' nominal model (``None`` loads the bundled
    AUV-R). Pass a fitted vehicle through :func:`~auvlog.plausibility.gate_fitted` first
    (the report does), so that no implausible fitted value reaches the plant.
    ``scenario`` defaults to :func:`scenario_from_log` (thrust saturation on); each result's
    ``metadata`` also gives the ``max_thrust_N`` (None without saturation) and
    ``torque_limit_Nm`` (0 = none) the rerun applied.
    ``progress`` is called with a short message before each run. For long logs, bound the
    memory: ``max_rows`` logs every k-th control tick, k the least whole number that keeps a
    run within ``max_rows`` rows (``metadata["log_every_ticks"]``; the ITAE of such a run is
    the trapezoid over its logged rows), and ``columns`` keeps only those columns.
    """
    veh = vehicle if isinstance(vehicle, Vehicle) else load_vehicle(vehicle)
    ls = scenario or scenario_from_log(frame, uncertainty=uncertainty)
    limits = {"max_thrust_N": list(veh.thrusters.max_thrust_N) if ls.scenario.saturation
              else None, "torque_limit_Nm": list(veh.thrusters.torque_limit_Nm)}
    sc = ls.scenario
    every = 1 if max_rows is None else max(1, math.ceil(
        (sc.duration_s * sc.control_rate_hz + 1) / max_rows))
    out: dict[str, SimResult] = {}
    for c in controllers:
        if progress is not None:
            progress(f"rerun {c}")
        res = simulate(sc, c, vehicle=veh, uncertainty=sc.uncertainty,
                       log_rate_hz=sc.control_rate_hz / every if every > 1 else None)
        frame = res.frame if columns is None else res.frame[[x for x in columns
                                                             if x in res.frame]]
        out[c] = SimResult(frame, {**res.metadata, **limits, "log_every_ticks": every})
    return out


TRACKING_COLUMNS = ("t", *TRACKED, *TRACKED.values())
"""What :func:`itae_comparison` and the report's rerun figure read of a rerun."""


COVERAGE_PREFIX = "coverage_"
"""segment_itae's column of the fraction of a span covered by finite samples, per channel."""


def segment_itae(frame: pd.DataFrame, segments: Sequence[Segment], *,
                 degrees: bool = True, lost_control_at_s: float | None = None) -> pd.DataFrame:
    """ITAE (eq. 54) of u, psi, theta, z per segment and overall.

    Rows: ``segment`` = "all", 1, 2, ... with ``start_s``, ``end_s``, one column per
    tracked channel present (units: m/s s^2, deg s^2 (rad s^2 if not ``degrees``), m s^2)
    and ``coverage_<channel>``: the fraction of the span with finite samples. Where it is
    below 1 (NaN samples, or a gap in the time base: :func:`~auvlog.metrics.gap_threshold_s`)
    the ITAE is over the finite samples only (:func:`~auvlog.metrics.itae_over_finite`).
    Time in each segment counts from its start; "all" from the first sample. Times ascend
    (as in canonical logs and simulator frames): each span is a slice.
    ``lost_control_at_s`` (a rerun that stopped): the segments not finished by then and
    "all" get NaN, coverage 0.
    """
    t = frame["t"].to_numpy(dtype=float)
    t = t - t[0]
    step = gap_threshold_s(t)
    spans: list[tuple[object, float, float]] = [("all", 0.0, float(t[-1]))]
    spans += [(seg.index, seg.start_s, seg.end_s) for seg in segments]
    rows: list[dict[str, object]] = []
    cuts = []
    for label, start, stop in spans:
        rows.append({"segment": label, "start_s": start, "end_s": stop})
        m = slice(np.searchsorted(t, start, "left"), np.searchsorted(t, stop, "right"))
        done = lost_control_at_s is None or (label != "all" and stop < lost_control_at_s)
        cuts.append((m, done and m.stop - m.start > 1))
    for x, xd in TRACKED.items():
        if x not in frame or xd not in frame:
            continue
        e = tracking_errors(frame[[x, xd]])[x]  # one channel at a time (a long log's memory)
        if degrees and x in ANGLES:
            e *= math.degrees(1.0)
        for row, (m, go) in zip(rows, cuts, strict=True):
            p = itae_over_finite(t[m], e[m], max_step_s=step) if go else None
            row[x] = math.nan if p is None else p.value
            row[COVERAGE_PREFIX + x] = 0.0 if p is None else p.coverage
    return pd.DataFrame(rows)


def itae_comparison(log: pd.DataFrame | None, reruns: dict[str, SimResult],
                    segments: Sequence[Segment], *, degrees: bool = True) -> pd.DataFrame:
    """ITAE of the log (``source = "log"``) and each rerun, per segment and overall.

    Long format: columns ``source``, ``segment``, ``start_s``, ``end_s``, u, psi, theta, z,
    their ``coverage_<channel>`` (see :func:`segment_itae`) and ``lost_control_at_s``
    (NaN unless that rerun lost control).
    """
    parts = []
    if log is not None and "t" in log:
        parts.append(segment_itae(log, segments, degrees=degrees).assign(
            source="log", lost_control_at_s=math.nan))
    for name, res in reruns.items():
        lost = res.metadata.get("lost_control_at_s")
        parts.append(segment_itae(res.frame, segments, degrees=degrees,
                                  lost_control_at_s=lost).assign(
            source=name, lost_control_at_s=math.nan if lost is None else lost))
    if not parts:
        return pd.DataFrame(columns=["source", "segment", "start_s", "end_s"])
    df = pd.concat(parts, ignore_index=True)
    chans = [c for c in TRACKED if c in df]
    cols = ["source", "segment", "start_s", "end_s", *chans,
            *[COVERAGE_PREFIX + c for c in chans], "lost_control_at_s"]
    return df[cols]
