"""Interactive time-series plots for the HTML report (Bokeh, embedded inline: no network).

A plot is a stack of :class:`Panel` on one time axis: the panels share their x range (pan
or zoom one, all follow), the mouse wheel zooms, hovering shows the values, clicking a
legend entry hides its line. Series are decimated for display only (:func:`minmax_decimate`:
the minimum and the maximum of each pixel-wide time bucket, so a peak is never lost and a
10 h log costs no more than a 10 min one); the numerics never see the decimated data.
Static matplotlib figures stay the PDF's (and the HTML's wherever no plot is given).

Time in s since the log start; the units are the panels' (SI, angles in degrees).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

BUCKETS = 1200
"""Time buckets per series (about the plot's width in pixels): at most 2 samples each."""
PANEL_HEIGHT_PX = 190
FONT = "system-ui, 'DejaVu Sans', sans-serif"
DASH = {"solid": "solid", "dashed": [6, 4], "dotted": [2, 3]}


@dataclass(frozen=True)
class Series:
    """One line: ``y`` on the plot's time base; ``band`` a +-half-width to shade (same unit)."""

    label: str
    y: np.ndarray
    color: str
    dash: str = "solid"
    width: float = 1.5
    alpha: float = 1.0
    band: np.ndarray | None = None
    step: bool = False  # drawn as a staircase (set-points, PWM, modes)


@dataclass(frozen=True)
class Panel:
    """One y axis. ``flip``: values grow downwards (depth). ``labels``: tick texts for
    integer values (a mode timeline)."""

    ylabel: str
    series: list[Series]
    flip: bool = False
    labels: dict[int, str] = field(default_factory=dict)
    height_px: int = PANEL_HEIGHT_PX


def minmax_decimate(t: np.ndarray, y: np.ndarray, buckets: int = BUCKETS, *,
                    break_gaps: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Display decimation of the finite samples of ``y(t)``: per equal time bucket the two
    samples holding the minimum and the maximum (in time order), so peaks survive; a series
    of at most ``2 * buckets`` finite samples is kept whole. With ``break_gaps`` a NaN is
    inserted after every gap (finite samples more than 5 median steps apart), so lines
    break there (not for step signals: their samples are changes)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(t) & np.isfinite(y)
    tf, yf = t[ok], y[ok]
    if len(tf) < 2:
        return tf, yf
    if len(tf) > 2 * buckets and tf[-1] > tf[0]:
        b = np.minimum(((tf - tf[0]) / (tf[-1] - tf[0]) * buckets).astype(np.int64),
                       buckets - 1)
        order = np.lexsort((yf, b))  # by bucket, then by value
        bb = b[order]
        first = np.r_[True, bb[1:] != bb[:-1]]
        keep = np.union1d(order[first], order[np.r_[first[1:], True]])  # min, max
    else:
        keep = np.arange(len(tf))
    if not break_gaps:
        return tf[keep], yf[keep]
    dt = np.diff(tf)
    after = np.flatnonzero(dt > 5.0 * np.median(dt)) + 1  # first sample after each gap
    keep = np.union1d(keep, np.r_[after - 1, after])
    pos = np.searchsorted(keep, after)
    tk, yk = tf[keep], yf[keep]
    return np.insert(tk, pos, tk[pos - 1]), np.insert(yk, pos, np.nan)


def _style(fig: Any) -> None:
    for ax in (*fig.xaxis, *fig.yaxis):
        ax.axis_label_text_font = FONT
        ax.axis_label_text_font_size = "13px"
        ax.axis_label_text_font_style = "normal"
        ax.major_label_text_font_size = "12px"
    if fig.title is not None:
        fig.title.text_font = FONT
        fig.title.text_font_size = "14px"
    fig.grid.grid_line_alpha = 0.35
    fig.outline_line_color = None
    fig.toolbar.logo = None


def time_plot(t: np.ndarray, panels: Sequence[Panel], *, title: str, name: str,
              gaps: Sequence[tuple[float, float]] = (), starts: Sequence[float] = (),
              buckets: int = BUCKETS) -> Any:
    """A Bokeh layout of ``panels`` over ``t`` (s since the log start) with one shared x
    range (named ``name + "-x"``, so a page script or a test can find it), gaps shaded red,
    set-point segment starts as thin lines. Wheel zoom is active; box zoom, pan, reset and
    a PNG save are in the toolbar."""
    from bokeh.layouts import gridplot
    from bokeh.models import (
        BoxAnnotation,
        ColumnDataSource,
        FixedTicker,
        HoverTool,
        Range1d,
        Span,
    )
    from bokeh.plotting import figure

    t = np.asarray(t, dtype=float)
    t0, t1 = (float(np.nanmin(t)), float(np.nanmax(t))) if len(t) else (0.0, 1.0)
    t1 = t1 if t1 > t0 else t0 + 1.0
    x_range = Range1d(t0, t1, bounds=(t0, t1), name=f"{name}-x")
    figs = []
    for k, p in enumerate(panels):
        fig = figure(x_range=x_range, height=p.height_px, sizing_mode="stretch_width",
                     tools="xpan,xwheel_zoom,box_zoom,reset,save", active_scroll="xwheel_zoom",
                     active_drag="xpan", title=title if k == 0 else None,
                     y_axis_label=p.ylabel, x_axis_label="time since the log start [s]"
                     if k == len(panels) - 1 else None, name=f"{name}-{k}")
        for a, b in gaps:
            fig.add_layout(BoxAnnotation(left=a, right=b, fill_color="#d62728", fill_alpha=0.12,
                                         line_alpha=0))
        for s0 in starts[1:]:
            fig.add_layout(Span(location=s0, dimension="height", line_color="#999999",
                                line_width=0.8, line_dash=[2, 2]))
        lines = []
        for s in p.series:
            tt, yy = minmax_decimate(t, s.y, buckets, break_gaps=not s.step)
            data: dict[str, Any] = {"t": tt, "y": yy}
            if s.band is not None:
                _, lo = minmax_decimate(t, s.y - s.band, buckets)
                _, hi = minmax_decimate(t, s.y + s.band, buckets)
                if len(lo) == len(tt) == len(hi):
                    fig.varea(x=tt, y1=lo, y2=hi, fill_color=s.color, fill_alpha=0.18,
                              legend_label=f"{s.label} ±2σ")
            src = ColumnDataSource(data)
            kw = {"source": src, "line_color": s.color, "line_width": s.width,
                  "line_alpha": s.alpha, "line_dash": DASH[s.dash], "legend_label": s.label,
                  "name": s.label}
            r = (fig.step(x="t", y="y", mode="after", **kw) if s.step
                 else fig.line(x="t", y="y", **kw))
            lines.append(r)
        if not p.series:
            fig.text(x=[(t0 + t1) / 2], y=[0], text=["not in the log"], text_align="center",
                     text_color="#888888")
        if p.flip:
            fig.y_range.flipped = True
        if p.labels:
            fig.yaxis.ticker = FixedTicker(ticks=sorted(p.labels))
            fig.yaxis.major_label_overrides = {int(k): v for k, v in p.labels.items()}
        if lines:
            fig.add_tools(HoverTool(renderers=lines, mode="vline", tooltips=[
                ("", "$name"), ("t [s]", "@t{0.00}"), ("value", "@y{0.[000]}")]))
            fig.legend.location = "top_right"
            fig.legend.click_policy = "hide"
            fig.legend.label_text_font_size = "12px"
            fig.legend.background_fill_alpha = 0.6
            if len(lines) > 3:  # many lines: one row above the plot, not over the data
                fig.legend.orientation = "horizontal"
                fig.add_layout(fig.legend[0], "above")
        _style(fig)
        figs.append(fig)
    return gridplot([[f] for f in figs], sizing_mode="stretch_width", merge_tools=True,
                    toolbar_location="right")


def embed(plots: Sequence[Any]) -> tuple[str, list[str]]:
    """``(head, divs)``: BokehJS (inline, only the core bundle) with the plots' one script,
    and one ``<div>`` per plot. Nothing on the page refers to anything outside it."""
    from bokeh.embed import components
    from bokeh.resources import Resources

    if not plots:
        return "", []
    script, divs = components(list(plots))
    js = Resources(mode="inline", components=["bokeh"]).render_js()
    return js + "\n" + script, list(divs)


# ----------------------------------------------------------------------------- report plots
def _t(frame: Any) -> np.ndarray:
    t = frame["t"].to_numpy(dtype=float)
    return t - t[0]


def tracking(frame: Any, starts: Sequence[float], gaps: Sequence[tuple[float, float]]) -> Any:
    """u, yaw, depth and pitch against their set-points (the tracking figure's panels)."""
    from auvlog.report import figures as figs

    panels = []
    for ch, sp, label, scale in figs.TRACK_ROWS:
        series = []
        x, xd = figs._col(frame, ch), figs._col(frame, sp)
        for y, lab, color, dash in ((x, "log", figs.CONTROLLER_COLORS["log"], "solid"),
                                    (xd, "set-point", figs.SETPOINT_STYLE["color"], "dashed")):
            if y is not None:
                y = y * scale
                series.append(Series(lab, figs.break_wraps(y) if ch == "psi" else y, color,
                                     dash, 1.6 if lab == "log" else 1.4))
        panels.append(Panel(label, series, flip=ch == "z"))
    return time_plot(_t(frame), panels, title="Tracking: log against set-points",
                     name="tracking", gaps=gaps, starts=starts)


def forces(frame: Any, estimates: Any, starts: Sequence[float],
           gaps: Sequence[tuple[float, float]], *, estimate_label: str,
           smooth_s: float = 5.0) -> Any:
    """Commanded X, Z, M, N against delivered = commanded + d_hat (``smooth_s`` running
    means, eqs. 29-32), the raw command faint; simulator truth dotted."""
    from auvlog.report import figures as figs

    t = _t(frame)
    panels = []
    for cmd, dh, act, label in figs.FORCE_ROWS:
        c, d, a = figs._col(frame, cmd), figs._col(estimates, dh), figs._col(frame, act)
        series = []
        if c is not None:
            series += [Series("commanded (raw)", c, figs.ESTIMATE_COLORS["commanded"],
                              width=0.8, alpha=0.25),
                       Series(f"commanded ({figs.fmt_s(smooth_s)} mean)",
                              figs.running_mean(t, c, smooth_s),
                              figs.ESTIMATE_COLORS["commanded"])]
            if d is not None and len(d) == len(c):
                series.append(Series(estimate_label, figs.running_mean(t, c + d, smooth_s),
                                     figs.ESTIMATE_COLORS["observer"]))
        if a is not None:
            series.append(Series("delivered (simulator truth)",
                                 figs.running_mean(t, a, smooth_s), figs.TRUTH_STYLE["color"],
                                 "dotted"))
        panels.append(Panel(label, series))
    return time_plot(t, panels, title="Forces and moments: commanded against delivered",
                     name="forces", gaps=gaps, starts=starts)


def loss(frame: Any, estimates: Any, columns: dict[str, str],
         gaps: Sequence[tuple[float, float]], starts: Sequence[float], *,
         band: str | None = None) -> Any:
    """Thrust loss per thruster (eq. 39), one panel each: every estimate in ``columns``
    (label -> column template; the last bold, with its +-2 sigma ``band``), truth dotted."""
    from auvlog.report import figures as figs

    panels = []
    for i in range(1, 5):
        series = []
        for j, (label, tmpl) in enumerate(columns.items()):
            y = figs._col(estimates, tmpl.format(i=i))
            if y is None:
                continue
            last = j == len(columns) - 1
            sd = figs._col(estimates, band.format(i=i)) if band and last else None
            series.append(Series(label, y, figs.THRUSTER_COLORS[i], width=2.0 if last else 0.8,
                                 alpha=1.0 if last else 0.35,
                                 band=None if sd is None else 2 * sd))
        tru = figs._col(frame, f"loss_true_{i}")
        if tru is not None:
            series.append(Series("simulator truth", tru, figs.TRUTH_STYLE["color"], "dotted"))
        panels.append(Panel(f"ΔT_{i} [N] ({figs.THRUSTER_NAMES[i]})", series))
    return time_plot(_t(frame), panels, title="Thrust loss per thruster", name="loss",
                     gaps=gaps, starts=starts)
