"""The report's sections (summary, quality, tracking, forces, loss, misalignment, constants,
rerun), each built from what the analysis of :mod:`auvlog.report.build` left in a
:class:`ReportContext`; a section whose inputs are missing says so instead of failing."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from auvlog.metrics import TRACKED
from auvlog.plausibility import GateResult, Refusal
from auvlog.report import figures as figs
from auvlog.report import interactive as ix
from auvlog.report.document import (
    SECTIONS,
    Level,
    Notice,
    ReportFigure,
    Section,
    Table,
    fmt,
    fmt_ci,
    fmt_duration,
)
from auvlog.report.loading import LoadedLog
from auvlog.report.stream import LogNumbers
from auvlog.schema import N_THRUSTERS
from auvlog.sim import SimResult
from auvlog.sim.rerun import (
    COVERAGE_PREFIX,
    LogScenario,
    Segment,
    itae_comparison,
    segment_itae,
)
from auvlog.table import median_rate
from auvlog.vehicle import Vehicle

NAV_CHANNELS = ("u", "v", "w", "p", "q", "r", "x", "y", "z", "phi", "theta", "psi")
SETPOINT_CHANNELS = ("u_d", "psi_d", "z_d", "theta_d")
FORCE_CHANNELS = ("X", "Z", "M", "N")
THRUSTER_FIELDS = ("n", "T_pd", "V", "I")
COVERAGE_GROUPS: dict[str, tuple[str, ...]] = {
    "velocities u v w": ("u", "v", "w"),
    "rates q r": ("q", "r"),
    "position x y": ("x", "y"),
    "depth z": ("z",),
    "attitude θ ψ": ("theta", "psi"),
    "set-points": SETPOINT_CHANNELS,
    "controller X Z M N": FORCE_CHANNELS,
    **{f"thruster {i}": tuple(f"{f}_{i}" for f in THRUSTER_FIELDS)
       for i in range(1, N_THRUSTERS + 1)},
}
"""Rows of the coverage figure: group label -> channels."""
COVERAGE_CHANNELS = tuple(c for g in COVERAGE_GROUPS.values() for c in g)


GAP_WARN_FRACTION = 0.05
"""Gaps covering more than this fraction of the mission are a warning."""


@dataclass
class ReportContext:
    """What the analysis learnt about one mission: the log, the file's and the fitted vehicle,
    gaps, observer estimates, reruns, the gate's refusals and the notices so far.

    ``numbers``: the whole-log numbers (:class:`~auvlog.report.stream.LogNumbers`); ``view``:
    what the figures draw of a streamed log (every k-th row, all columns; None: the log in
    memory, whose ``frame`` is every column), ``estimates`` then being its rows too.
    """

    log: LoadedLog
    vehicle: Vehicle
    fitted: Vehicle
    gaps: list[tuple[float, float]]
    estimates: pd.DataFrame | None = None
    estimate_source: str = ""
    loss_columns: dict[str, str] = field(default_factory=dict)
    scenario: LogScenario | None = None
    reruns: dict[str, SimResult] = field(default_factory=dict)
    gate: GateResult | None = None
    tank_fits: dict[Any, Any] | None = None
    warnings: list[Notice] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    numbers: LogNumbers = field(default_factory=LogNumbers)
    view: pd.DataFrame | None = None

    @property
    def frame(self) -> pd.DataFrame:
        return self.log.frame

    @property
    def shown(self) -> pd.DataFrame:
        """The log as the figures draw it (:attr:`view`, else :attr:`frame`)."""
        return self.frame if self.view is None else self.view

    def has(self, col: str) -> bool:
        """The log has channel ``col`` with at least one finite value."""
        return self.numbers.has(col)

    @property
    def starts(self) -> list[float]:
        return [s.start_s for s in self.scenario.segments] if self.scenario else [0.0]

    def warn(self, level: Level, message: str, section: str = "") -> None:
        self.warnings.append(Notice(level, message, section))


def has_data(frame: pd.DataFrame, col: str) -> bool:
    """``col`` is in ``frame`` with at least one finite value."""
    return col in frame and bool(np.isfinite(frame[col].to_numpy(dtype=float)).any())


def thruster_channels(ctx: ReportContext) -> dict[int, list[str]]:
    """Per thruster: the fields (n, T_pd, V, I) that have data."""
    return {i: [f for f in THRUSTER_FIELDS if ctx.has(f"{f}_{i}")]
            for i in range(1, N_THRUSTERS + 1)}


def refusal_text(r: Refusal) -> tuple[str, str]:
    """The refused and the used value of a gate refusal, in display units."""
    if r.key.startswith("misalignment.gamma_rad"):
        return (f"{fmt(math.degrees(r.value), 3)} deg" if math.isfinite(r.value) else "–",
                f"{fmt(math.degrees(r.used), 3)} deg")
    unit = " m" if r.key.startswith("misalignment.l_m") else ""
    return f"{fmt(r.value)}{unit}", f"{fmt(r.used)}{unit}"


def mission_sections(ctx: ReportContext) -> list[Section]:
    """The sections of :data:`~auvlog.report.document.SECTIONS`, in page order."""
    return [_summary(ctx), _quality(ctx), _tracking(ctx), _forces(ctx), _loss(ctx),
            _misalignment(ctx), _constants(ctx), _rerun(ctx)]


def _segment_table(segments: list[Segment], sources: dict[str, str]) -> Table:
    rows = []
    for s in segments:
        v = s.values
        rows.append([f"S{s.index}", fmt(s.start_s), fmt(s.end_s), fmt_duration(s.duration_s),
                     fmt(v.get("u_d")), fmt(math.degrees(v.get("psi_d", math.nan))),
                     fmt(v.get("z_d")), fmt(math.degrees(v.get("theta_d", math.nan)))])
    assumed = [k for k, src in sources.items() if src != "log"]
    cap = "Set-point sequence detected from the log (held steps)."
    if assumed:
        cap += " Assumed (not in the log): " + ", ".join(assumed) + "."
    return Table(["segment", "start [s]", "end [s]", "duration", "u_d [m/s]", "ψ_d [deg]",
                  "z_d [m]", "θ_d [deg]"], rows, cap)


def _summary(ctx: ReportContext) -> Section:
    f = ctx.frame
    sec = Section("summary", dict(SECTIONS)["summary"])
    t = f["t"].to_numpy(dtype=float)
    dur = float(t[-1] - t[0])
    rate = median_rate(t) or math.nan  # as `auvlog info` says
    dist, how = ctx.numbers.distance()
    start = ctx.log.start_time_utc or "not recorded (log times are relative)"
    rows = [
        ["log", ctx.log.source],
        ["start time (UTC)", str(start)],
        ["duration", f"{fmt_duration(dur)} ({fmt(dur)} s)"],
        ["samples", f"{len(t):,} at {fmt(rate, 3)} Hz (median interval)"],
        ["distance travelled", "–" if dist is None else f"{fmt(dist)} m ({how})"],
    ]
    if has_data(f, "z"):
        rows.append(["depth range", f"{fmt(np.nanmin(f['z']))} to {fmt(np.nanmax(f['z']))} m"])
    if has_data(f, "u"):
        rows.append(["mean speed", f"{fmt(np.nanmean(f['u']))} m/s"])
    rows.append(["vehicle", f"{ctx.vehicle.name} ({Path(ctx.vehicle.source).name})"])
    if ctx.log.metadata.get("simulation"):
        sim = ctx.log.metadata["simulation"]
        rows.append(["simulated log", f"{sim.get('scenario')} with {sim.get('controller')} "
                     f"(noise {sim.get('noise')})"])
    sec.tables.append(Table(["", ""], rows, "Mission at a glance."))
    if ctx.scenario is not None:
        sec.tables.append(_segment_table(ctx.scenario.segments, ctx.scenario.sources))
    # Channels present.
    th = thruster_channels(ctx)
    crow = []
    for group, chans in (("navigation", NAV_CHANNELS), ("set-points", SETPOINT_CHANNELS),
                         ("controller forces", FORCE_CHANNELS)):
        have = [c for c in chans if ctx.has(c)]
        miss = [c for c in chans if c not in have]
        crow.append([group, " ".join(have) or "none", " ".join(miss) or "–"])
    for i in range(1, N_THRUSTERS + 1):
        have = [f"{x}_{i}" for x in th[i]]
        miss = [f"{x}_{i}" for x in THRUSTER_FIELDS if x not in th[i]]
        crow.append([f"thruster {i} ({figs.THRUSTER_NAMES[i]})", " ".join(have) or "none",
                     " ".join(miss) or "–"])
    known = set(COVERAGE_CHANNELS) | set(NAV_CHANNELS) | {"t"}
    other = [c for c in ctx.shown.columns if c not in known]
    if other:
        crow.append(["other columns", f"{len(other)}: " + " ".join(other[:24])
                     + (" …" if len(other) > 24 else ""), "–"])
    sec.tables.append(Table(["group", "present", "missing"], crow, "Channels in the log."))
    missing_th = [i for i in th if not {"n", "T_pd"} <= set(th[i])]
    if missing_th:
        ctx.warn("missing", "no shaft speed n_i or commanded thrust T_pd_i for thruster(s) "
                 + ", ".join(map(str, missing_th)) + ": thrust loss cannot be estimated for "
                 "them (the gain observer needs n and T_pd, or V and the motor constants)",
                 "loss")
    sec.figures.append(ReportFigure(figs.track_figure(ctx.shown, ctx.starts),
                                    "Plan view, coloured per set-point segment."))
    return sec


def _quality(ctx: ReportContext) -> Section:
    f = ctx.frame
    sec = Section("quality", dict(SECTIONS)["quality"])
    q = ctx.log.quality
    t = f["t"].to_numpy(dtype=float)
    dur = float(t[-1] - t[0]) or 1.0
    gap_total = sum(b - a for a, b in ctx.gaps)
    if q is None:
        sec.status = "partial"
        sec.notes.append(Notice("missing", "no ingest quality report in this log (it was not "
                                "made by `auvlog ingest`); gaps are inferred from the time base",
                                "quality"))
        problems: list[str] = []
    else:
        problems = list(q.get("problems", []))
        rows = [
            ["rows read", fmt(q.get("rows_read", math.nan))],
            ["rows without a time (removed)", fmt(q.get("rows_without_time", 0))],
            ["duplicated timestamps (removed)", fmt(q.get("duplicate_timestamps_removed", 0))],
            ["backward time steps (sorted)", fmt(q.get("non_monotonic_time", 0))],
            ["empty cells", fmt(sum((q.get("empty_cells") or {}).values()))],
            ["cells that are not numbers (NaN)", fmt(sum((q.get("bad_cells") or {}).values()))],
            [f"gaps > {q.get('gap_threshold_s', 1.0):g} s", fmt(len(q.get("gaps", [])))],
            ["clock jumps", fmt(len(q.get("clock_jumps", [])))],
            ["corrupt records (not decoded)", fmt(q.get("bad_data", 0))],
        ]
        for name, n in (q.get("out_of_range") or {}).items():
            lim = (q.get("range_limits") or {}).get(name)
            rows.append([f"{name} out of range (|{name}| > {fmt(lim, 3)})", fmt(n)])
        sec.tables.append(Table(["check", "count"], rows, "Ingest quality report."))
    meaning = []
    if ctx.gaps:
        frac = gap_total / dur
        meaning.append(
            f"{len(ctx.gaps)} gap(s), {fmt(gap_total)} s in all ({100 * frac:.1f} % of the "
            "mission), shaded red in every time plot. Nothing is interpolated across a gap; the "
            "observers restart from their last estimate after it, so force and loss estimates "
            "just after a gap are transients, not thruster behaviour. ITAE over a span with gaps "
            "is given over the finite samples, with the fraction of the span they cover.")
        if frac > GAP_WARN_FRACTION:
            ctx.warn("warning", f"gaps cover {100 * frac:.0f} % of the mission: tracking ITAE "
                     "and loss estimates describe only the logged part", "quality")
    else:
        meaning.append("No gaps: estimates cover the whole mission.")
    oor = {k: v for k, v in ((q or {}).get("out_of_range") or {}).items() if v}
    if oor:
        meaning.append(
            "Out-of-range values (" + ", ".join(f"{k}: {v}" for k, v in oor.items()) + ") are "
            "kept but beyond the vehicle's limits: a shaft speed above the limit means the "
            "thrust curve is extrapolated there, so loss estimates at those times are uncertain.")
        ctx.warn("warning", "out-of-range values in " + ", ".join(oor), "quality")
    repaired = [p for p in problems if any(w in p for w in ("removed", "sorted", "NaN", "empty"))]
    if repaired:
        meaning.append("Repaired at ingest: " + "; ".join(repaired) + ". These affect single "
                       "samples and do not bias the estimates.")
    meaning += [f"The file is {k[0].lower()}{k[1:]}: it is read up to the cut (counted as one "
                "corrupt record)." for k in (q or {}).get("bad_data_detail", {})
                if k.startswith("truncated")]
    if not problems and q is not None:
        meaning.append("The ingest found no problems.")
    sec.text += meaning
    sec.figures.append(ReportFigure(
        figs.coverage_figure(ctx.shown, COVERAGE_GROUPS, ctx.gaps),
        "Where each channel has data. A red band in a thruster channel is a time when its "
        "loss cannot be estimated."))
    return sec


def _tracking(ctx: ReportContext) -> Section:
    f = ctx.frame
    sec = Section("tracking", dict(SECTIONS)["tracking"])
    missing = [f"{x} / {xd}" for x, xd in TRACKED.items() if not (has_data(f, x) and has_data(f, xd))]
    if missing:
        sec.status = "partial"
        sec.notes.append(Notice("missing", "no ITAE for " + ", ".join(missing)
                                + " (channel or set-point not in the log)", "tracking"))
    sec.figures.append(ReportFigure(figs.tracking_figure(ctx.shown, ctx.starts, ctx.gaps),
                                    "Measured (black) against the set-point (dashed).",
                                    ix.tracking(ctx.shown, ctx.starts, ctx.gaps)))
    if ctx.scenario is not None:
        table = segment_itae(f, ctx.scenario.segments)
        sec.tables.append(_itae_table(table, "ITAE (eq. 54) of the mission per set-point "
                                      "segment (time from the segment start) and overall (time "
                                      "from the log start)."))
    return sec


_ITAE_UNITS = {"u": "u [m/s·s²]", "psi": "ψ [deg·s²]", "z": "z [m·s²]", "theta": "θ [deg·s²]"}


def _itae_table(table: pd.DataFrame, caption: str) -> Table:
    chans = [c for c in ("u", "psi", "z", "theta") if c in table]
    rows = []
    for _, r in table.iterrows():
        seg = "all" if r["segment"] == "all" else f"S{r['segment']}"
        rows.append([seg, f"{fmt(r['start_s'])}–{fmt(r['end_s'])} s",
                     *[_itae_cell(r, c) for c in chans]])
    return Table(["segment", "span", *[_ITAE_UNITS[c] for c in chans]], rows,
                 caption + _COVERAGE_NOTE)


def _forces(ctx: ReportContext) -> Section:
    f, est = ctx.shown, ctx.estimates
    sec = Section("forces", dict(SECTIONS)["forces"])
    if not any(ctx.has(c) for c in FORCE_CHANNELS):
        sec.mark_missing("the log has no controller forces X, Z, M, N")
    if est is None or not any(has_data(est, f"d_hat_{k}") for k in (1, 3, 4, 5)):
        sec.status = "partial" if sec.status == "ok" else sec.status
        sec.notes.append(Notice("missing", "no TD-observer estimate d_hat: delivered forces "
                                "are not shown", "forces"))
    label = f"delivered ({ctx.estimate_source or 'observer'})"
    sec.text.append("Delivered = commanded + the TD observer's force/moment error estimate "
                    "d̂ (eqs. 29-32). A persistent offset between the lines is the force the "
                    "thrusters do not deliver: misalignment plus thrust loss.")
    sec.figures.append(ReportFigure(figs.forces_figure(f, est, ctx.starts, ctx.gaps,
                                                       estimate_label=label),
                                    "Generalized forces (paper Figs. 13-16, 27).",
                                    ix.forces(f, est, ctx.starts, ctx.gaps,
                                              estimate_label=label)))
    if any(thruster_channels(ctx)[i] for i in range(1, 5)) or any(
            ctx.has(f"F_{i}") for i in range(1, 5)):
        note = ctx.extra.get("F_hat_note", "")
        sec.figures.append(ReportFigure(
            figs.thruster_thrust_figure(f, est, ctx.gaps, estimate_label=label,
                                        estimate_column=ctx.extra.get("F_column", "F_hat_{i}")),
            "Commanded against delivered thrust per thruster (paper Figs. 17-20, 30)."
            + (f" Here {note}." if note else "")))
    return sec


def _loss(ctx: ReportContext) -> Section:
    f, est = ctx.shown, ctx.estimates
    sec = Section("loss", dict(SECTIONS)["loss"])
    if not ctx.loss_columns:
        sec.status = "missing"
        sec.figures.append(ReportFigure(figs.empty_figure(
            "No thrust-loss estimate: see the notes above for what is missing."),
            "Thrust loss needs thruster speeds and commands and the observer replay."))
        return sec
    sec.text.append(
        "ΔT_i is the thrust a thruster loses against eq. (38)'s C_n n|n| (eq. 39). The gain "
        "observer (eq. 43) runs causally and is noisy; the smoother, where given, uses the "
        "whole log and is the estimate to trust. Loss should grow with speed and thrust "
        "(paper Figs. 23, 29, 35); a loss that does not is a sign of a wrong C_n.")
    band = "loss_smooth_std_{i}" if "smoother" in ctx.loss_columns else None
    sec.figures.append(ReportFigure(
        figs.loss_time_figure(f, est, ctx.loss_columns, ctx.gaps, ctx.starts, band=band),
        f"Thrust loss per thruster over time ({ctx.estimate_source}).",
        ix.loss(f, est, ctx.loss_columns, ctx.gaps, ctx.starts, band=band)))
    label, col = list(ctx.loss_columns.items())[-1]
    sec.figures.append(ReportFigure(
        figs.loss_scatter_figure(f, est, col, label),
        "Loss against |u| (top) and against commanded thrust (bottom): paper Figs. 23 and 29."))
    rows = []
    for i in range(1, N_THRUSTERS + 1):
        q = ctx.numbers.loss.get(col.format(i=i))  # every row, not the figures' rows
        if q is None:
            rows.append([f"thruster {i}", "–", "–", "–", "–"])
            continue
        sd = "–"
        if band and (b := ctx.numbers.loss.get(band.format(i=i))) is not None:
            sd = fmt(2 * b[0])
        k = ctx.numbers.slope(col.format(i=i), f"T_pd_{i}", 10)
        slope = "–" if k is None else f"{100 * k:.1f} %"
        rows.append([f"thruster {i}", fmt(q[0]), fmt(q[1]), sd, slope])
    sec.tables.append(Table(["thruster", "median ΔT [N]", "95th pct ΔT [N]", "typical ±2σ [N]",
                             "ΔT per |T_pd| (LS slope)"], rows,
                            f"Loss summary ({label}). The slope is the fraction of the "
                            "commanded thrust that is lost."))
    return sec


def wrench_map_notice(r2: list[float]) -> Notice | None:
    """A warning naming the axes where the wrench map explains the force error worse than
    its mean (R² < 0), None if there are none."""
    worse = [d for d, r in zip(FORCE_CHANNELS, r2, strict=False) if r < 0.0]
    if not worse:
        return None
    return Notice("warning", f"the wrench map explains the force error worse than its mean on "
                  f"{', '.join(worse)} (R² < 0): the error there is not the misalignment's "
                  "(observer lag, drift, loss or noise); the angles the reruns use come from "
                  "the vehicle's motion, not from this map", "misalignment")


def _misalignment(ctx: ReportContext) -> Section:
    f, est = ctx.shown, ctx.estimates
    sec = Section("misalignment", dict(SECTIONS)["misalignment"])
    fit = ctx.extra.get("misalignment_fit")
    base = ctx.vehicle.misalignment
    sec.text.append(
        "A misaligned thruster (eqs. 7-8) delivers part of its thrust on the wrong axis, so "
        "the force error the TD observers see grows in proportion to the command (paper Figs. "
        "24, 28). The slope of each panel is that proportion; near 0 means well aligned.")
    if fit is None:
        sec.status = "missing" if est is None else "partial"
        sec.notes.append(Notice("missing", "no misalignment fit (it needs the TD observers' "
                                "d̂ and the commanded X, Z, M, N)", "misalignment"))
    else:
        sec.text.append(
            f"Wrench-map least squares ({fit.regressor} regressor, {fit.n_samples:,} samples; "
            "auvlog.fit.misalignment): γ_i and l_i with 95 % intervals where the log "
            "identifies them; the others keep the vehicle file's value.")
        sec.figures.append(ReportFigure(
            figs.misalignment_params_figure(
                np.degrees(fit.gamma_rad), 1.96 * np.degrees(fit.gamma_std),
                fit.identifiable_gamma, np.degrees(np.asarray(base.gamma_rad))),
            "Mounting angles γ_1..γ_8: estimate with 95 % interval (filled where "
            "identifiable) against the vehicle file (open diamonds)."))
        rows = []
        for i in range(8):
            g, sd = math.degrees(fit.gamma_rad[i]), 1.96 * math.degrees(fit.gamma_std[i])
            rows.append([f"γ_{i + 1}", fmt(g, 3), f"± {fmt(sd, 2)}",
                         "yes" if fit.identifiable_gamma[i] else "no",
                         fmt(math.degrees(base.gamma_rad[i]), 3)])
        sec.tables.append(Table(["angle", "estimate [deg]", "95 %", "identifiable",
                                 "vehicle file [deg]"], rows, "Mounting angles."))
        r2 = " · ".join(f"{d} {r:.2f}" for d, r in zip(FORCE_CHANNELS, fit.r2, strict=False))
        sec.text.append(f"R² of the wrench map per axis: {r2} (the share of the TD observers' "
                        "force error that the map explains; the angles come from the motion).")
        if (worse := wrench_map_notice(fit.r2)) is not None:
            sec.notes.append(worse)
    slopes = {cmd: ctx.numbers.slope(dh, cmd, 2) for cmd, dh, _, _ in figs.FORCE_ROWS}
    sec.figures.append(ReportFigure(figs.misalignment_figure(f, est, slopes),
                                    "Force/moment error estimate against the command."))
    sec.tables.append(Table(
        ["", "values"],
        [["γ_1..γ_8 [deg] (reruns)", " ".join(f"{math.degrees(g):.2f}"
                                               for g in ctx.fitted.misalignment.gamma_rad)],
         ["l_1..l_12 [m] (reruns)", " ".join(f"{x:.3f}" for x in ctx.fitted.misalignment.l_m)]],
        "Misalignment used by the reruns' plant."))
    return sec


def _constants(ctx: ReportContext) -> Section:
    sec = Section("constants", dict(SECTIONS)["constants"])
    prov = ctx.vehicle.provenance.get("thrust_curve") if ctx.vehicle.provenance else None
    th = ctx.vehicle.thrusters
    if ctx.tank_fits:
        from auvlog.report.thrust_curve_plot import plot_thrust_curve

        rows = []
        for k, fit in ctx.tank_fits.items():
            idx = int(str(k)) - 1 if str(k).isdigit() and 1 <= int(str(k)) <= 4 else None
            before = fmt(th.C_n[idx]) if idx is not None else "–"
            rows.append([str(k), fit.model, fmt(fit.C_n_eq38), fmt_ci(fit.C_n_eq38_ci95),
                         before, f"{fit.r2:.4f}", f"{fit.n_points}"])
        cap = "Thrust curve F = C_n n|n| (eq. 38) fitted to the tank test, 95 % intervals."
        if "tank_all" in ctx.extra:
            cap += " " + ctx.extra["tank_all"] + "."
        sec.tables.append(Table(["thruster", "model", "C_n [N/(rev/s)²]", "95 % interval",
                                 "vehicle file", "R²", "points"], rows, cap))
        sec.figures.append(ReportFigure(plot_thrust_curve(ctx.tank_fits, title="tank test"),
                                        "Tank data, fitted curve and residuals per thruster."))
        sec.text.append("The replay and the reruns use the fitted C_n.")
    elif prov:
        rows = []
        for i in range(1, N_THRUSTERS + 1):
            e = prov.get(f"thruster_{i}")
            if e:
                rows.append([str(i), str(e.get("model", "")), fmt(e.get("C_n")),
                             fmt_ci(e.get("C_n_ci95")), fmt(e.get("n_points"))])
        sec.tables.append(Table(["thruster", "model", "C_n [N/(rev/s)²]", "95 % interval",
                                 "points"], rows,
                                f"Constants fitted earlier ({prov.get('tool', 'fit')}, "
                                f"{prov.get('date', '')}), from the vehicle file's provenance."))
    tf = ctx.vehicle.provenance.get("thruster_fit") if ctx.vehicle.provenance else None
    if tf:
        rows = []
        for i in range(1, N_THRUSTERS + 1):
            e = tf.get(f"thruster_{i}") or {}
            for key, label in (("K_1", "K_1 [N·m/(rev/s)²]"), ("K_2", "K_2 [N·m/N]"),
                               ("tau", "τ [s]"), ("K_n", "K_n [N·m·s]"), ("J_m", "J_m [kg·m²]"),
                               ("C_n", "C_n [N/(rev/s)²]")):
                c = e.get(key)
                if isinstance(c, dict):  # auvlog.fit.thruster.Constant.to_dict()
                    value = fmt(c.get("value")) + ("" if c.get("identified", True)
                                                   else " (not identified, kept)")
                    rows.append([str(i), label, value, fmt_ci(c.get("ci95")), fmt(c.get("vehicle"))])
        if rows:
            sec.tables.append(Table(["thruster", "constant", "fitted", "95 % interval",
                                     "before"], rows,
                                    f"Thruster constants fitted from lake logs ({tf.get('tool')},"
                                    f" {tf.get('date', '')}), from the vehicle's provenance."))
        for w in tf.get("warnings", []):
            ctx.warn("warning", f"thruster fit: {w}", "constants")
    if not (ctx.tank_fits or prov or tf):
        sec.mark_missing("no fitted constants: give --tank TANK.csv or a vehicle file written "
                         "by `auvlog fit thrust-curve --write-vehicle`")
    sec.tables.append(Table(
        ["constant", *[f"thruster {i}" for i in range(1, 5)]],
        [["C_n [N/(rev/s)²] (used)", *[fmt(c) for c in ctx.fitted.thrusters.C_n]],
         ["τ [s]", *[fmt(c) for c in th.tau]],
         ["R_a [Ω]", *[fmt(c) for c in ctx.vehicle.motor.R_a_ohm]],
         ["K_e [V·s/rad]", *[fmt(c) for c in ctx.vehicle.motor.K_e_Vs_rad]]],
        "Thruster constants in use."))
    if not sec.figures:
        sec.figures.append(ReportFigure(_constants_figure(ctx.fitted),
                                        "Thrust curves in use (eq. 38)."))
    return sec


def _constants_figure(veh: Vehicle) -> Figure:
    fig = Figure(figsize=(figs.WIDTH_IN * 0.6, 3.0), layout="constrained")
    ax = fig.add_subplot()
    lim = max(math.sqrt(m / c) for m, c in zip(veh.thrusters.max_thrust_N, veh.thrusters.C_n,
                                                strict=True))
    n = np.linspace(-lim, lim, 200)
    for i, c in enumerate(veh.thrusters.C_n, start=1):
        ax.plot(n, c * n * np.abs(n), color=figs.THRUSTER_COLORS[i], lw=1.5,
                ls=("-", "--", "-.", ":")[i - 1], label=f"thruster {i}: C_n = {fmt(c)}")
    ax.set_xlabel("shaft speed n [rev/s]")
    ax.set_ylabel("thrust F [N]")
    ax.set_title("Thrust curves in use (no fit)")
    ax.legend()
    return fig


def _rerun(ctx: ReportContext) -> Section:
    sec = Section("rerun", dict(SECTIONS)["rerun"])
    if ctx.scenario is None or not ctx.reruns:
        sec.status = "missing"
        sec.figures.append(ReportFigure(figs.empty_figure("no rerun"), "No rerun."))
        return sec
    f = ctx.frame
    meta = next(iter(ctx.reruns.values())).metadata
    limits = ", ".join(f"{fmt(x)}" for x in meta.get("max_thrust_N") or []) or "none"
    torque = ", ".join(fmt(x) for x in meta.get("torque_limit_Nm", []))
    sec.text.append(
        f"Each controller is simulated on the mission's set-points from the logged initial "
        f"state, with the {'fitted ' if ctx.tank_fits else ''}vehicle as plant (its "
        f"misalignment and thrust-loss model switched on) and as the controllers' nominal "
        f"model; control law: {meta.get('control_law', '')}; gain observer: "
        f"{meta.get('gain_observer', '')}. Thrust commands are clipped at the vehicle's "
        f"max_thrust_N ({limits} N) and motor torques at its torque_limit_Nm ({torque} N·m, "
        "0 = none). The rerun has no measurement noise and no currents, so it shows what each "
        "controller does with this vehicle, not a replica of the mission.")
    cut: dict[str, float] = {}
    for name, r in ctx.reruns.items():
        t_lost = r.metadata.get("lost_control_at_s")
        if t_lost is not None:
            cut[name] = float(t_lost)
            ctx.warn("warning", f"the {name} rerun lost control at t = {fmt(t_lost)} s "
                     f"({r.metadata.get('lost_control')}): it stops there and has no overall "
                     "ITAE", "rerun")
    sec.figures.append(ReportFigure(
        figs.rerun_figure(ctx.shown, {k: r.frame for k, r in ctx.reruns.items()}, ctx.starts, cut=cut),
        "Reruns overlaid on the log (grey); set-points dashed. A rerun that loses control is "
        "drawn up to that moment (×)."))
    comp = itae_comparison(f, ctx.reruns, ctx.scenario.segments)
    sec.figures.append(ReportFigure(figs.itae_figure(comp),
                                    "Overall ITAE per channel (log scale, lower is better)."))
    sec.tables.append(_comparison_table(comp))
    if ctx.gate is not None and ctx.gate.refused:
        rows = [[r.label, *refusal_text(r), r.reason] for r in ctx.gate.refused]
        sec.tables.append(Table(["value", "fitted (refused)", "used (vehicle file)", "why"], rows,
                                "Fitted values the plausibility gate refused (auvlog."
                                "plausibility: |γ| ≤ 10 deg, |l| ≤ 0.1 m, thruster and motor "
                                "constants within a factor 3 of the vehicle file)."))
    return sec


def _itae_cell(r: pd.Series, c: str) -> str:
    """An ITAE cell: the value, its coverage where gaps left part of the span out, or the
    time the run lost control."""
    lost = r.get("lost_control_at_s", math.nan)
    v = float(r[c])
    if not math.isfinite(v) and math.isfinite(lost):
        return f"lost control at {fmt(lost)} s"
    cov = float(r.get(COVERAGE_PREFIX + c, 1.0))
    if math.isfinite(v) and cov < 1.0:
        return f"{fmt(v)} ({100 * cov:.1f} % covered)"
    return fmt(v)


_COVERAGE_NOTE = (" 'x % covered': the log has gaps (NaN samples or rows missing) in that "
                  "span; the ITAE is over the finite samples, which cover x % of it.")


def _comparison_table(comp: pd.DataFrame) -> Table:
    chans = [c for c in ("u", "psi", "z", "theta") if c in comp]
    rows: list[list[str]] = []
    hl: set[tuple[int, int]] = set()
    for seg, grp in comp.groupby("segment", sort=False):
        start = len(rows)
        for _, r in grp.iterrows():
            label = "all" if seg == "all" else f"S{seg}"
            rows.append([label, str(r["source"]), *[_itae_cell(r, c) for c in chans]])
        ctrl = grp[grp["source"] != "log"]
        for j, c in enumerate(chans):
            vals = ctrl[c].to_numpy(dtype=float)
            if np.isfinite(vals).any():
                best = int(np.nanargmin(vals))
                pos = list(grp["source"]).index(ctrl["source"].iloc[best])
                hl.add((start + pos, 2 + j))
    return Table(["segment", "source", *[_ITAE_UNITS[c] for c in chans]], rows,
                 "ITAE of the mission (log) and of each rerun, per segment and overall; the "
                 "best rerun per segment and channel is bold." + _COVERAGE_NOTE, hl)
