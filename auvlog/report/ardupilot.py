"""Report sections of an ArduPilot log: parameters, flight modes, messages, battery, outputs.

What Flight Review shows of a PX4 log, for a ``.BIN`` or ``.tlog``
(:func:`auvlog.ingest.mavlink_reader.ardupilot_events` reads it): the parameters (those that
differ from the firmware default first, where the log gives defaults), the mode and arming
timeline, the STATUSTEXT / MSG messages, battery voltage, current and charge drawn, and the
servo (thruster) outputs per channel. Each section has a static figure (the PDF's) and an
interactive plot (the HTML page's). Times are s since the log's first battery, output or
attitude record; SI inside, PWM shown in µs and charge in mAh as ArduPilot users read them.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from auvlog.errors import AuvlogError
from auvlog.ingest.mavlink_reader import ArduPilotLog, ardupilot_events, sniff_ardupilot
from auvlog.report import figures as figs
from auvlog.report import interactive as ix
from auvlog.report.document import Notice, ReportFigure, Section, Table, fmt

SECTIONS = (
    ("parameters", "Parameters"),
    ("modes", "Flight modes and arming"),
    ("messages", "Messages"),
    ("battery", "Battery"),
    ("outputs", "Outputs (servo / thruster PWM)"),
)
"""The ArduPilot sections' keys and titles, in page order (after Data quality)."""

US = 1e6  # s -> µs (display)
MAH = 1 / 3.6  # C -> mAh (display)
NEUTRAL_US = 1500.0
COLORS = ("#4477AA", "#EE6677", "#228833", "#CCBB44", "#66CCEE", "#AA3377", "#BBBBBB",
          "#000000")
Warn = Callable[[str, str, str], None]


def find_ardupilot(log: Any, metadata: dict[str, Any]) -> tuple[ArduPilotLog | None, str]:
    """The ArduPilot events of a report's ``log``: the log itself if it is a ``.BIN`` /
    ``.tlog``, else (a table ingested from one) the raw log its metadata names, if it lies
    beside the table. ``(None, why not)`` for any other log; ``why`` is empty when the log
    never was an ArduPilot log."""
    if not isinstance(log, str | Path):
        return None, ""
    path = Path(log)
    try:
        with path.open("rb") as fh:
            raw = sniff_ardupilot(fh.read(16)) is not None
    except OSError:
        return None, ""
    if not raw:
        name = Path(str(metadata.get("source") or "")).name  # a name, never a path
        if metadata.get("source_format") not in ("dataflash", "tlog") or not name:
            return None, ""
        path = path.with_name(name)
        if not path.is_file():
            return None, (f"the table was ingested from {metadata.get('source')}, which is "
                          "not beside it: report the .BIN/.tlog itself (with --map) for its "
                          "parameters, modes, messages, battery and outputs")
    try:
        return ardupilot_events(path), ""
    except AuvlogError as err:
        return None, f"cannot read the ArduPilot log: {err}"


def _t_label() -> str:
    return "time since the log start [s]"


def _parameters(ap: ArduPilotLog, baseline: ArduPilotLog | None = None,
                baseline_name: str = "") -> Section:
    """The parameters: those that differ from the firmware defaults (a .BIN gives them) and
    from ``baseline``'s (another log of the vehicle, named ``baseline_name``), then all."""
    sec = Section("parameters", dict(SECTIONS)["parameters"])
    p, d = ap.parameters, ap.defaults
    if not p:
        return sec.mark_missing("the log holds no parameters (PARM / PARAM_VALUE)")
    changed = [k for k, v, dv in parameter_diff(p, d) if v is not None and dv is not None]
    sec.text.append(f"{len(p):,} parameters" + (f" ({ap.firmware})" if ap.firmware else "")
                    + (f"; {len(changed)} differ from the firmware default." if d else
                       "; this log type records no defaults (a .BIN does)."))
    if changed:
        sec.tables.append(Table(["parameter", "value", "default"],
                                [[k, fmt(p[k], 6), fmt(d[k], 6)] for k in changed],
                                "Parameters that differ from the firmware default."))
    if baseline is not None:
        diff = parameter_diff(p, baseline.parameters)
        sec.text.append(f"{len(diff)} parameter(s) differ from {baseline_name}.")
        if diff:
            sec.tables.append(Table(["parameter", "this log", baseline_name],
                                    [[k, fmt(a, 6), fmt(b, 6)] for k, a, b in diff],
                                    f"Parameters that differ from {baseline_name} "
                                    "(– : not in that log)."))
    rows = [[k, fmt(p[k], 6), fmt(d.get(k), 6)] for k in sorted(p)]
    sec.tables.append(Table(["parameter", "value", "default"], rows,
                            f"All {len(p):,} parameters (last value logged).", collapsed=True))
    return sec


def parameter_diff(this: dict[str, float], other: dict[str, float]
                   ) -> list[tuple[str, float | None, float | None]]:
    """``(name, this value, other value)`` of every parameter whose values differ (relative
    1e-6) or that only one of the two has (None there), sorted by name."""
    out = []
    for k in sorted(this.keys() | other.keys()):
        a, b = this.get(k), other.get(k)
        if a is None or b is None or not np.isclose(a, b, rtol=1e-6, atol=1e-9):
            out.append((k, a, b))
    return out


def _modes(ap: ArduPilotLog, t_end: float) -> Section:
    sec = Section("modes", dict(SECTIONS)["modes"])
    if not ap.modes and not ap.armed:
        return sec.mark_missing("the log records no mode or arming (MODE, ARM, EV, HEARTBEAT)")
    events = sorted([(t, "mode", name) for t, _, name in ap.modes]
                    + [(t, "arming", "armed" if a else "disarmed") for t, a in ap.armed])
    armed_s = _armed_time(ap.armed, t_end)
    sec.text.append(f"{len(ap.modes)} mode change(s), armed for {fmt(armed_s)} s of "
                    f"{fmt(t_end)} s.")
    sec.tables.append(Table(["t [s]", "event", "state"],
                            [[fmt(t), k, v] for t, k, v in events],
                            "Mode and arming changes (a HEARTBEAT log: each change once)."))
    names = sorted({(n, name) for _, n, name in ap.modes})
    level = {n: k for k, (n, _) in enumerate(names)}
    # both step signals on the union of their change times (and the end)
    t_all = np.union1d([t for t, *_ in events], [t_end])
    mode_y = _hold(np.array([t for t, *_ in ap.modes]),
                   np.array([level[n] for _, n, _ in ap.modes], dtype=float), t_all)
    arm_y = _hold(np.array([t for t, _ in ap.armed]),
                  np.array([float(a) for _, a in ap.armed]), t_all)
    fig = figs._figure(2.8)
    axes = fig.subplots(2, 1, sharex=True, height_ratios=[max(len(names), 1), 1])
    axes[0].step(t_all, mode_y, where="post", color=COLORS[0], lw=2)
    axes[0].set_yticks(range(len(names)), [name for _, name in names])
    axes[0].set_ylabel("mode")
    axes[1].step(t_all, arm_y, where="post", color=COLORS[1], lw=2)
    axes[1].set_yticks([0, 1], ["disarmed", "armed"])
    axes[1].set_xlabel(_t_label())
    fig.suptitle("Flight mode and arming", fontweight="bold", fontsize=10)
    panels = [
        ix.Panel("mode", [ix.Series("mode", mode_y, COLORS[0], width=2.5, step=True)]
                 if ap.modes else [], labels={k: name for k, (_, name) in enumerate(names)}),
        ix.Panel("arming", [ix.Series("armed", arm_y, COLORS[1], width=2.5, step=True)]
                 if ap.armed else [], labels={0: "disarmed", 1: "armed"}),
    ]
    sec.figures.append(ReportFigure(fig, "Flight mode (top) and arming (bottom) over time.",
                                    ix.time_plot(t_all, panels, title="Flight mode and arming",
                                                 name="modes")))
    return sec


def _hold(t: np.ndarray, y: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Zero-order hold of a step signal (changes at ``t``) sampled at ``at`` (NaN before the
    first change or without any)."""
    if not len(t):
        return np.full(len(at), np.nan)
    k = np.searchsorted(t, at, side="right") - 1
    return np.where(k >= 0, y[np.clip(k, 0, len(y) - 1)], np.nan)


def _armed_time(armed: list[tuple[float, bool]], t_end: float) -> float:
    total = 0.0
    for (t, a), nxt in zip(armed, [*(t for t, _ in armed[1:]), t_end], strict=True):
        if a:
            total += max(nxt - max(t, 0.0), 0.0)
    return total


def _messages(ap: ArduPilotLog) -> Section:
    sec = Section("messages", dict(SECTIONS)["messages"])
    if not ap.messages:
        return sec.mark_missing("the log holds no text messages (MSG / STATUSTEXT)")
    sec.text.append(f"{len(ap.messages)} message(s) from the autopilot; a negative time is "
                    "before the log's data start (boot).")
    cols = ["t [s]", "severity", "message"] if ap.format == "tlog" else ["t [s]", "message"]
    rows = [[fmt(t), sev, text] if ap.format == "tlog" else [fmt(t), text]
            for t, sev, text in ap.messages]
    sec.tables.append(Table(cols, rows, "Text messages (STATUSTEXT in a tlog, MSG in a .BIN; "
                                        "a .BIN records no severity).",
                            collapsed=len(rows) > 40))
    return sec


def _battery(ap: ArduPilotLog) -> Section:
    sec = Section("battery", dict(SECTIONS)["battery"])
    b = ap.battery
    if not b or not len(b["t"]):
        return sec.mark_missing("the log has no battery records (BAT / SYS_STATUS)")
    t = b["t"]
    rows_def = (("voltage", "voltage [V]", 1.0), ("current", "current [A]", 1.0),
                ("consumed", "charge drawn [mAh]", MAH))
    rows = []
    panels = []
    fig = figs._figure(5.0)
    axes = fig.subplots(3, 1, sharex=True)
    for ax, (key, label, k), color in zip(axes, rows_def, COLORS, strict=False):
        y = figs.plottable(b[key]) * k
        have = bool(np.isfinite(y).any())
        if have:
            ax.plot(t, y, color=color, lw=1.3)
            rows.append([label, fmt(np.nanmin(y)), fmt(np.nanmedian(y)), fmt(np.nanmax(y))])
        else:
            ax.text(0.5, 0.5, f"{key} not in the log", transform=ax.transAxes, ha="center",
                    color="#888888")
            rows.append([label, "–", "–", "–"])
        ax.set_ylabel(label)
        panels.append(ix.Panel(label, [ix.Series(key, y, color)] if have else []))
    axes[-1].set_xlabel(_t_label())
    fig.suptitle("Battery", fontweight="bold", fontsize=10)
    src = "SYS_STATUS (charge: BATTERY_STATUS)" if ap.format == "tlog" else "BAT (first monitor)"
    sec.tables.append(Table(["quantity", "min", "median", "max"], rows,
                            f"Battery from {src}, {len(t):,} samples."))
    cur = b["current"]
    if np.isfinite(cur).any() and np.nanmedian(cur) < 0:
        sec.notes.append(Notice("warning", "the battery current is negative (median "
                                f"{fmt(np.nanmedian(cur))} A): a current-sensor sign or offset "
                                "problem (BATT_AMP_OFFSET, BATT_AMP_PERVLT); the current and "
                                "charge are not to be trusted", "battery"))
    sec.figures.append(ReportFigure(fig, "Battery voltage, current and charge drawn.",
                                    ix.time_plot(t, panels, title="Battery", name="battery")))
    return sec


def _outputs(ap: ArduPilotLog) -> Section:
    sec = Section("outputs", dict(SECTIONS)["outputs"])
    o = ap.outputs
    if not o or not len(o["t"]):
        return sec.mark_missing("the log has no servo outputs (RCOU / SERVO_OUTPUT_RAW)")
    t = o["t"]
    chans = [c for c in o if c != "t"]
    used = [c for c in chans if np.isfinite(o[c]).any() and np.nanmax(o[c]) > 0]
    rows = []
    for c in chans:
        y = o[c] * US
        if c not in used:
            rows.append([c, "–", "–", "–", "no output"])
            continue
        moving = float(np.mean(np.abs(y - NEUTRAL_US) > 25.0))
        rows.append([c, fmt(np.nanmin(y)), fmt(np.nanmedian(y)), fmt(np.nanmax(y)),
                     f"{100 * moving:.0f} %"])
    sec.tables.append(Table(["channel", "min [µs]", "median [µs]", "max [µs]",
                             "time off neutral (|PWM − 1500| > 25 µs)"], rows,
                            "Servo outputs per channel (ArduSub: SERVOn = motor n)."))
    fig = figs._figure(3.4)
    ax = fig.add_subplot()
    series = []
    for k, c in enumerate(used):
        color = COLORS[k % len(COLORS)]
        ls = "-" if k < len(COLORS) else "--"
        ax.step(t, o[c] * US, where="post", color=color, lw=1.1, ls=ls, label=f"ch {c}")
        series.append(ix.Series(f"ch {c}", o[c] * US, color,
                                dash="solid" if k < len(COLORS) else "dashed", width=1.3,
                                step=True))
    ax.set_ylabel("PWM [µs]")
    ax.set_xlabel(_t_label())
    ax.legend(loc="upper right", ncols=min(len(used), 7))
    ax.set_title("Servo outputs")
    sec.figures.append(ReportFigure(fig, "PWM per output channel (1500 µs = thruster stopped).",
                                    ix.time_plot(t, [ix.Panel("PWM [µs]", series, height_px=340)],
                                                 title="Servo outputs", name="outputs")))
    return sec


def ardupilot_sections(ap: ArduPilotLog, warn: Warn, baseline: ArduPilotLog | None = None,
                       baseline_name: str = "") -> list[Section]:
    """The five sections of :data:`SECTIONS`; ``warn(level, message, section)`` gets what
    belongs at the top of the page (a truncated file). ``baseline``: another log whose
    parameters are compared with this one's (named ``baseline_name`` on the page)."""
    if ap.truncated:
        warn("warning", f"{ap.truncated}: everything before the cut is shown", "parameters")
    ends = [float(a[-1]) for a in (ap.battery.get("t"), ap.outputs.get("t")) if a is not None
            and len(a)] + [t for t, *_ in ap.modes] + [t for t, _ in ap.armed]
    t_end = max(ends, default=0.0)
    return [_parameters(ap, baseline, baseline_name), _modes(ap, t_end), _messages(ap),
            _battery(ap), _outputs(ap)]
