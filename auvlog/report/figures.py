"""Report figures: matplotlib only, no file I/O, no pyplot state.

Every function returns a :class:`matplotlib.figure.Figure` sized for a laptop screen
(10 in wide at 100 dpi). Conventions shared by all figures:

* set-points are dashed grey; the log is black; the reruns use :data:`CONTROLLER_COLORS`;
* thrusters 1..4 use :data:`THRUSTER_COLORS` everywhere (1 left main, 2 right main,
  3 front vertical, 4 back vertical);
* simulator truth (only in simulated logs) is dotted;
* gaps in the log are shaded red, set-point steps are thin vertical lines labelled S1, S2, ...;
* time in s since the log start; yaw and pitch in deg, depth positive down (axis inverted);
* a sample that is not finite or beyond :data:`PLOT_MAX` is not drawn (:func:`plottable`),
  so a log or a rerun that diverged cannot break a figure.

Draw and save figures inside :func:`style` so that fonts and sizes match.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from auvlog.angles import wrap_angles

CONTROLLER_COLORS = {"log": "#222222", "smc": "#AA3377", "ssc": "#EE7733", "smc-dob": "#009988"}
"""Colour per source: the logged mission and each controller rerun (Paul Tol's palette)."""
THRUSTER_COLORS = {1: "#4477AA", 2: "#EE6677", 3: "#228833", 4: "#CCBB44"}
THRUSTER_NAMES = {1: "left main", 2: "right main", 3: "front vertical", 4: "back vertical"}
SETPOINT_STYLE = {"color": "#777777", "ls": (0, (5, 3)), "lw": 1.4}
TRUTH_STYLE = {"color": "#555555", "ls": ":", "lw": 1.3}
GAP_COLOR = "#d62728"
ESTIMATE_COLORS = {"commanded": "#222222", "observer": "#0077BB", "smoother": "#EE3377",
                   "gain observer": "#0077BB", "truth": "#555555"}

WIDTH_IN = 10.0
PLOT_MAX = 1e15
"""Largest |value| drawn (any SI unit); beyond it a sample is a divergence, not data."""
MAX_POINTS = 4000
"""Longest series drawn; longer ones are thinned by a stride (the figure is 1000 px wide)."""

STYLE = {
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.titleweight": "bold",
    "axes.labelsize": 9.0,
    "axes.grid": True,
    "grid.alpha": 0.25,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.fontsize": 8.0,
    "legend.frameon": False,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "figure.dpi": 100,
    "savefig.dpi": 100,
    "svg.fonttype": "path",
    "font.family": "DejaVu Sans",
}

TRACK_ROWS = (
    ("u", "u_d", "surge speed u [m/s]", 1.0),
    ("psi", "psi_d", "yaw ψ [deg]", math.degrees(1.0)),
    ("z", "z_d", "depth z [m]", 1.0),
    ("theta", "theta_d", "pitch θ [deg]", math.degrees(1.0)),
)
"""(channel, set-point, axis label, scale to the plotted unit) of the tracking figures."""

FORCE_ROWS = (
    ("X", "d_hat_1", "X_act", "surge force X [N]"),
    ("Z", "d_hat_3", "Z_act", "heave force Z [N]"),
    ("M", "d_hat_4", "M_act", "pitch moment M [N·m]"),
    ("N", "d_hat_5", "N_act", "yaw moment N [N·m]"),
)
"""(commanded, TD-observer disturbance, simulator truth, label): delivered = commanded + d."""


@contextlib.contextmanager
def style() -> Iterator[None]:
    """The report's matplotlib style (use around drawing and saving)."""
    with matplotlib.rc_context(STYLE):
        yield


def _figure(height_in: float, width_in: float = WIDTH_IN) -> Figure:
    return Figure(figsize=(width_in, height_in), layout="constrained")


def thin(n: int, max_points: int = MAX_POINTS) -> slice:
    """Stride slice keeping at most about ``max_points`` of ``n`` samples."""
    return slice(None, None, max(1, math.ceil(n / max_points)))


def plottable(x: np.ndarray) -> np.ndarray:
    """``x`` with every sample that is not finite or beyond :data:`PLOT_MAX` set to NaN."""
    x = np.asarray(x, dtype=float)
    return np.where(np.isfinite(x) & (np.abs(x) <= PLOT_MAX), x, np.nan)


def _col(frame: pd.DataFrame | None, name: str) -> np.ndarray | None:
    if frame is None or name not in frame:
        return None
    x = plottable(frame[name].to_numpy(dtype=float))
    return x if np.isfinite(x).any() else None


def running_mean(t: np.ndarray, y: np.ndarray, window_s: float) -> np.ndarray:
    """Centred running mean of ``y`` over ``window_s`` (s), NaN-aware (for noisy commands)."""
    y = np.asarray(y, dtype=float)
    if len(t) < 3:
        return y
    dt = float(np.nanmedian(np.diff(t)))
    k = min(round(window_s / dt), len(y)) if dt > 0 else 1  # a log shorter than the window
    if k < 2:
        return y
    ok = np.isfinite(y)
    kern = np.ones(k)
    num = np.convolve(np.where(ok, y, 0.0), kern, mode="same")
    den = np.convolve(ok.astype(float), kern, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    out[~ok] = np.nan
    return out


def break_wraps(deg: np.ndarray, jump: float = 180.0) -> np.ndarray:
    """Insert NaN where a wrapped angle (deg) jumps by more than ``jump`` so lines break."""
    y = np.asarray(deg, dtype=float).copy()
    d = np.abs(np.diff(y))
    y[1:][d > jump] = np.nan
    return y


def shade_gaps(ax: Axes, gaps: Sequence[tuple[float, float]], *, label: bool = False) -> None:
    """Shade the log's gaps (s) in red."""
    for k, (a, b) in enumerate(gaps):
        ax.axvspan(a, b, color=GAP_COLOR, alpha=0.15, lw=0,
                   label="gap in the log" if (label and k == 0) else None)


def mark_segments(ax: Axes, starts: Sequence[float], *, labels: bool = False) -> None:
    """Thin vertical lines at the set-point steps; ``labels`` writes S1, S2, ... on top."""
    for k, s in enumerate(starts):
        if k:
            ax.axvline(s, color="#999999", lw=0.7, zorder=0)
        if labels:
            ax.text(s, 1.0, f" S{k + 1}", transform=ax.get_xaxis_transform(), va="bottom",
                    ha="left", fontsize=8, color="#555555")


def _robust_limits(arrays: Sequence[np.ndarray | None], pad: float = 0.12) -> tuple[float, float]:
    vals = [a[np.isfinite(a)] for a in arrays if a is not None]
    vals = [v for v in vals if len(v)]
    if not vals:
        return (-1.0, 1.0)
    allv = np.concatenate(vals)
    lo, hi = np.percentile(allv, [0.2, 99.8])
    span = hi - lo
    if span <= 0:
        span = max(abs(hi), 1.0) * 0.1
    return float(lo - pad * span), float(hi + pad * span)


def fmt_s(s: float) -> str:
    """'5 s'."""
    return f"{s:g} s"


def empty_figure(message: str, height_in: float = 1.2) -> Figure:
    """A small figure that says why there is nothing to plot."""
    fig = _figure(height_in)
    fig.text(0.5, 0.5, message, ha="center", va="center", fontsize=10, color="#666666")
    return fig


# ----------------------------------------------------------------------------- summary
def track_figure(frame: pd.DataFrame, starts: Sequence[float]) -> Figure:
    """Plan view of the track (x north up, y east right, m), coloured per set-point segment."""
    fig = _figure(4.6, 4.8)
    ax = fig.add_subplot()
    x, y, t = _col(frame, "x"), _col(frame, "y"), frame["t"].to_numpy(dtype=float)
    if x is None or y is None:
        ax.text(0.5, 0.5, "no position (x, y) in the log", ha="center", transform=ax.transAxes)
        ax.set_axis_off()
        return fig
    t = t - t[0]
    edges = [*starts[1:], np.inf]
    lo = 0.0
    cmap = matplotlib.colormaps["viridis"]
    for k, hi in enumerate(edges):
        a, b = np.searchsorted(t, lo, "left"), np.searchsorted(t, hi, "right")
        s = slice(a, b, thin(b - a).step)
        c = cmap(k / max(len(edges) - 1, 1))
        ax.plot(y[s], x[s], color=c, lw=1.8, label=f"S{k + 1}")
        lo = hi
    i0 = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    if len(i0):
        ax.plot(y[i0[0]], x[i0[0]], "o", color="#222222", ms=6, label="start")
        ax.plot(y[i0[-1]], x[i0[-1]], "s", color="#222222", ms=6, label="end")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east y [m]")
    ax.set_ylabel("north x [m]")
    ax.set_title("Track (plan view)")
    ax.legend(loc="best", ncols=2)
    return fig


def coverage_figure(frame: pd.DataFrame, groups: Mapping[str, Sequence[str]],
                    gaps: Sequence[tuple[float, float]] = ()) -> Figure:
    """Which channel groups have data when: one row per group, coloured by the fraction of
    the group's channels with a finite sample (blue all, pink some, red none); grey rows are
    groups absent from the log. Channels of a group missing from the log are named."""
    t = frame["t"].to_numpy(dtype=float)
    t = t - t[0]
    nb = max(min(len(t), 600), 1)
    edges = np.linspace(t[0], t[-1], nb + 1)
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, nb - 1)
    cnt = np.maximum(np.bincount(idx, minlength=nb), 1)
    names = list(groups)
    img = np.full((len(names), nb), np.nan)
    labels = []
    for r, g in enumerate(names):
        chans = list(groups[g])
        have = [c for c in chans if c in frame]
        miss = [c for c in chans if c not in frame]
        labels.append(g + (f"  (no {' '.join(miss)})" if miss and have else ""))
        if not have:
            continue
        ok = np.isfinite(frame[have].to_numpy(dtype=float)).mean(axis=1)
        img[r] = np.bincount(idx, weights=ok, minlength=nb) / cnt
    fig = _figure(0.9 + 0.26 * len(names))
    ax = fig.add_subplot()
    cmap = matplotlib.colors.LinearSegmentedColormap.from_list(
        "cov", [GAP_COLOR, "#f4c7c3", "#3b5b7a"]).with_extremes(bad="#e6e6e6")
    ax.imshow(np.ma.masked_invalid(img), aspect="auto", cmap=cmap, vmin=0, vmax=1,
              interpolation="nearest", extent=(t[0], t[-1], len(names) - 0.5, -0.5))
    for r in range(len(names)):
        if np.isnan(img[r]).all():
            ax.text(t[0] + 0.5 * (t[-1] - t[0]), r, "not in the log", va="center",
                    ha="center", fontsize=8, color="#666666")
    ax.set_yticks(range(len(names)), labels)
    ax.grid(False)
    for a, b in gaps:
        ax.axvspan(a, b, color=GAP_COLOR, alpha=0.35, lw=0)
    ax.set_xlabel("time since the log start [s]")
    ax.set_title("Channel coverage: blue = data, red = missing samples, grey = not logged")
    return fig


# ----------------------------------------------------------------------------- tracking
def tracking_figure(frame: pd.DataFrame, starts: Sequence[float],
                    gaps: Sequence[tuple[float, float]] = ()) -> Figure:
    """Speed, yaw, depth and pitch against their set-points (dashed), gaps shaded."""
    fig = _figure(8.4)
    axes = fig.subplots(4, 1, sharex=True)
    t = frame["t"].to_numpy(dtype=float)
    t = t - t[0]
    s = thin(len(t))
    for k, (ax, (ch, sp, label, scale)) in enumerate(zip(axes, TRACK_ROWS, strict=True)):
        x, xd = _col(frame, ch), _col(frame, sp)
        shade_gaps(ax, gaps, label=(k == 0))
        mark_segments(ax, starts, labels=(k == 0))
        if x is None:
            ax.text(0.5, 0.5, f"{ch} not in the log", transform=ax.transAxes, ha="center",
                    color="#888888")
        else:
            y = x * scale
            y = break_wraps(y) if ch == "psi" else y
            ax.plot(t[s], y[s], color=CONTROLLER_COLORS["log"], lw=1.0, label="log")
        if xd is not None:
            yd = xd * scale
            yd = break_wraps(yd) if ch == "psi" else yd
            ax.plot(t[s], yd[s], **SETPOINT_STYLE, label="set-point")
        ax.set_ylabel(label)
        if ch == "z":
            ax.invert_yaxis()
    axes[-1].set_xlabel("time since the log start [s]")
    fig.suptitle("Tracking: log (black) against set-points (dashed)", fontweight="bold",
                 fontsize=10)
    h, lab = axes[0].get_legend_handles_labels()
    fig.legend(h, lab, loc="outside lower center", ncols=3)
    return fig


def rerun_figure(frame: pd.DataFrame | None, reruns: Mapping[str, pd.DataFrame],
                 starts: Sequence[float], *, cut: Mapping[str, float] | None = None) -> Figure:
    """The reruns (one colour per controller) over the log (grey) and the set-points.

    The y range follows the log and the set-points. ``cut`` maps a rerun to the time (s) it
    lost control: it is drawn up to then and marked with a cross.
    """
    cut = dict(cut or {})
    fig = _figure(8.6)
    axes = fig.subplots(4, 1, sharex=True)
    ref = frame if frame is not None else next(iter(reruns.values()))
    handles: dict[str, Any] = {}
    for k, (ax, (ch, sp, label, scale)) in enumerate(zip(axes, TRACK_ROWS, strict=True)):
        mark_segments(ax, starts, labels=(k == 0))
        shown: list[np.ndarray | None] = []
        if frame is not None and _col(frame, ch) is not None:
            t = frame["t"].to_numpy(dtype=float)
            t = t - t[0]
            s = thin(len(t))
            y = plottable(frame[ch].to_numpy(dtype=float)) * scale
            y = break_wraps(y) if ch == "psi" else y
            (h,) = ax.plot(t[s], y[s], color="#9a9a9a", lw=1.4, label="log")
            handles["log"] = h
            shown.append(y)
        spd = _col(ref, sp)
        if spd is not None:
            t = ref["t"].to_numpy(dtype=float)
            t = t - t[0]
            s = thin(len(t))
            yd = spd * scale
            yd = break_wraps(yd) if ch == "psi" else yd
            (h,) = ax.plot(t[s], yd[s], **SETPOINT_STYLE, label="set-point", zorder=5)
            handles["set-point"] = h
            shown.append(yd)
        series = []
        for name, rf in reruns.items():
            t = rf["t"].to_numpy(dtype=float)
            raw = plottable(rf[ch].to_numpy(dtype=float))
            y = break_wraps(np.degrees(wrap_angles(raw))) if ch == "psi" else raw * scale
            if name in cut:
                keep = t <= cut[name]
                t, y = t[keep], y[keep]
            series.append((name, t, y))
        lo, hi = _robust_limits(shown or [y for _, _, y in series])
        if ch == "psi":
            lo, hi = max(lo, -185.0), min(hi, 185.0)
        for name, t, y in series:
            s = thin(len(t))
            lab = f"rerun {name}" + (f" (lost control at {cut[name]:.0f} s)" if name in cut else "")
            (h,) = ax.plot(t[s], y[s], color=CONTROLLER_COLORS.get(name), lw=1.3, label=lab)
            handles[lab] = h
            if name in cut and len(t):
                ax.plot(t[-1], np.clip(y[-1], lo, hi) if np.isfinite(y[-1]) else lo, "x",
                        color=CONTROLLER_COLORS.get(name), ms=9, mew=2, clip_on=False)
        ax.set_ylim(lo, hi)
        if ch == "z":
            ax.invert_yaxis()
        ax.set_ylabel(label)
    axes[-1].set_xlabel("time since the log start [s]")
    fig.suptitle("Controller reruns on the mission's set-points", fontweight="bold",
                 fontsize=10)
    fig.legend(list(handles.values()), list(handles), loc="outside lower center",
               ncols=min(len(handles), 5))
    return fig


def itae_figure(table: pd.DataFrame) -> Figure:
    """Overall ITAE per channel (one panel each): one dot per source on a log axis, lower is
    better, the value printed beside it (with its coverage where gaps left samples out).
    A source that lost control (``lost_control_at_s``) or whose ITAE is not finite or beyond
    :data:`PLOT_MAX` is written, not drawn."""
    chans = [c for c in ("u", "psi", "z", "theta") if c in table]
    units = {"u": "m/s·s²", "psi": "deg·s²", "z": "m·s²", "theta": "deg·s²"}
    names = {"u": "speed", "psi": "yaw", "z": "depth", "theta": "pitch"}
    if not chans:
        return empty_figure("no tracked channel")
    overall = table[table["segment"] == "all"]
    srcs = list(overall["source"])
    lost = (overall["lost_control_at_s"].to_numpy(dtype=float) if "lost_control_at_s" in overall
            else np.full(len(srcs), np.nan))
    fig = _figure(0.9 + 0.32 * len(srcs))
    axes = fig.subplots(1, len(chans), squeeze=False, sharey=True)[0]
    pos = np.arange(len(srcs))[::-1]
    for ax, ch in zip(axes, chans, strict=True):
        vals = overall[ch].to_numpy(dtype=float)
        cov_col = f"coverage_{ch}"
        cov = overall[cov_col].to_numpy(dtype=float) if cov_col in overall else np.ones(len(vals))
        ok = np.isfinite(vals) & (vals > 0) & (vals <= PLOT_MAX)
        for p, v, src, good, c, t_lost in zip(pos, vals, srcs, ok, cov, lost, strict=True):
            if not good:
                note = (f"lost control at {t_lost:.4g} s" if np.isfinite(t_lost)
                        else f"{v:.3g} (off scale)" if np.isfinite(v) and v > PLOT_MAX else "–")
                ax.text(0.02, p, f" {note}", va="center", fontsize=8,
                        transform=ax.get_yaxis_transform())
                continue
            color = CONTROLLER_COLORS.get(src, "#888888")
            ax.plot([v], [p], "o", ms=8, color=color)
            label = f"{v:.3g}" + (f" ({100 * c:.0f} %)" if c < 1.0 else "")
            ax.annotate(label, (v, p), xytext=(7, 0), textcoords="offset points",
                        va="center", fontsize=8)
        if ok.any():
            lo, hi = vals[ok].min(), vals[ok].max()
            ax.set_xlim(lo / 2.5, hi * 8)
        ax.set_xscale("log")
        ax.set_yticks(pos, srcs)
        ax.set_ylim(-0.6, len(srcs) - 0.4)
        ax.set_title(f"{names[ch]} [{units[ch]}]")
        ax.grid(axis="y", visible=False)
    return fig


# ----------------------------------------------------------------------------- forces
def forces_figure(frame: pd.DataFrame, estimates: pd.DataFrame | None,
                  starts: Sequence[float], gaps: Sequence[tuple[float, float]] = (), *,
                  estimate_label: str = "delivered (observer)", smooth_s: float = 5.0) -> Figure:
    """Commanded generalized forces against what was delivered.

    Delivered = commanded + the TD observer's disturbance estimate d_hat (eqs. 29-32) from
    ``estimates`` (a replay, or on-board estimates in the log); simulator truth dotted. The
    raw command is drawn faint; bold lines are ``smooth_s`` (s) running means.
    """
    fig = _figure(7.6)
    axes = fig.subplots(4, 1, sharex=True)
    t = frame["t"].to_numpy(dtype=float)
    t = t - t[0]
    s = thin(len(t))
    for k, (ax, (cmd, dh, act, label)) in enumerate(zip(axes, FORCE_ROWS, strict=True)):
        shade_gaps(ax, gaps, label=(k == 0))
        mark_segments(ax, starts, labels=(k == 0))
        c = _col(frame, cmd)
        d = _col(estimates, dh)
        a = _col(frame, act)
        shown = []
        if c is None:
            ax.text(0.5, 0.5, f"commanded {cmd} not in the log", transform=ax.transAxes,
                    ha="center", color="#888888")
        else:
            ax.plot(t[s], c[s], color=ESTIMATE_COLORS["commanded"], lw=0.6, alpha=0.25)
            cm = running_mean(t, c, smooth_s)
            ax.plot(t[s], cm[s], color=ESTIMATE_COLORS["commanded"], lw=1.3,
                    label=f"commanded ({fmt_s(smooth_s)} mean)")
            shown.append(cm)
            if d is not None and len(d) == len(c):
                dm = running_mean(t, c + d, smooth_s)
                ax.plot(t[s], dm[s], color=ESTIMATE_COLORS["observer"], lw=1.3,
                        label=estimate_label)
                shown.append(dm)
        if a is not None:
            ax.plot(t[s], running_mean(t, a, smooth_s)[s], **TRUTH_STYLE,
                    label="delivered (simulator truth)")
        if shown:
            ax.set_ylim(*_robust_limits(shown))
        ax.set_ylabel(label)
    axes[-1].set_xlabel("time since the log start [s]")
    fig.suptitle("Forces and moments: commanded against delivered", fontweight="bold",
                 fontsize=10)
    h, lab = axes[0].get_legend_handles_labels()
    fig.legend(h, lab, loc="outside lower center", ncols=4)
    return fig


def thruster_thrust_figure(frame: pd.DataFrame, estimates: pd.DataFrame | None,
                           gaps: Sequence[tuple[float, float]] = (), *,
                           estimate_column: str = "F_hat_{i}",
                           estimate_label: str = "delivered (estimate)",
                           smooth_s: float = 5.0) -> Figure:
    """Per thruster (2 x 2): commanded thrust T_pd_i against delivered thrust (N), as
    ``smooth_s`` (s) running means; the raw command faint."""
    fig = _figure(5.2)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    t = frame["t"].to_numpy(dtype=float)
    t = t - t[0]
    s = thin(len(t))
    for i, ax in enumerate(axes, start=1):
        shade_gaps(ax, gaps)
        cmd = _col(frame, f"T_pd_{i}")
        est = _col(estimates, estimate_column.format(i=i))
        tru = _col(frame, f"F_{i}")
        shown = []
        if cmd is not None:
            ax.plot(t[s], cmd[s], color=ESTIMATE_COLORS["commanded"], lw=0.5, alpha=0.25)
            cm = running_mean(t, cmd, smooth_s)
            ax.plot(t[s], cm[s], color=ESTIMATE_COLORS["commanded"], lw=1.2,
                    label=f"commanded ({fmt_s(smooth_s)} mean)")
            shown.append(cm)
        if est is not None:
            em = running_mean(t, est, smooth_s)
            ax.plot(t[s], em[s], color=THRUSTER_COLORS[i], lw=1.4, label=estimate_label)
            shown.append(em)
        if tru is not None:
            ax.plot(t[s], running_mean(t, tru, smooth_s)[s], **TRUTH_STYLE,
                    label="simulator truth")
        if not shown:
            ax.text(0.5, 0.5, f"no thrust channels for thruster {i}", transform=ax.transAxes,
                    ha="center", color="#888888")
        else:
            ax.set_ylim(*_robust_limits(shown))
        ax.set_title(f"thruster {i} ({THRUSTER_NAMES[i]})", color=THRUSTER_COLORS[i])
        ax.set_ylabel("thrust [N]")
        if i == 1:
            ax.legend(loc="upper right")
    for ax in axes[2:]:
        ax.set_xlabel("time [s]")
    return fig


# ----------------------------------------------------------------------------- thrust loss
def loss_time_figure(frame: pd.DataFrame, estimates: pd.DataFrame | None,
                     columns: Mapping[str, str], gaps: Sequence[tuple[float, float]] = (),
                     starts: Sequence[float] = (), *, band: str | None = None) -> Figure:
    """Thrust loss Delta_T_i (N) per thruster over time, one panel each (2 x 2).

    ``columns`` maps a label to a column template in ``estimates``, e.g.
    ``{"gain observer": "loss_hat_{i}", "smoother": "loss_smooth_{i}"}``; the first is drawn
    thin and faint, the last (the one to trust) bold, and the y range follows the last.
    ``band`` (a column template of the last estimate's standard deviation, N) shades
    +-2 sigma. Simulator truth (``loss_true_i`` in the log) is dotted.
    """
    fig = _figure(5.4)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    t = frame["t"].to_numpy(dtype=float)
    t = t - t[0]
    s = thin(len(t))
    for i, ax in enumerate(axes, start=1):
        shade_gaps(ax, gaps)
        mark_segments(ax, starts)
        shown = []
        for j, (label, tmpl) in enumerate(columns.items()):
            y = _col(estimates, tmpl.format(i=i))
            if y is None:
                continue
            last = j == len(columns) - 1
            sd = _col(estimates, band.format(i=i)) if (band and last) else None
            if sd is not None:
                ax.fill_between(t[s], (y - 2 * sd)[s], (y + 2 * sd)[s], color=THRUSTER_COLORS[i],
                                alpha=0.2, lw=0, label="±2σ")
            ax.plot(t[s], y[s], color=THRUSTER_COLORS[i], lw=0.6 if j == 0 else 1.8,
                    alpha=0.3 if j == 0 and len(columns) > 1 else 1.0, label=label,
                    zorder=3 if last else 2)
            if last or len(columns) == 1:
                shown.append(y)
        tru = _col(frame, f"loss_true_{i}")
        if tru is not None:
            ax.plot(t[s], tru[s], **TRUTH_STYLE, label="simulator truth")
            shown.append(tru)
        if shown:
            ax.set_ylim(*_robust_limits(shown))
            ax.legend(loc="upper right")
        else:
            ax.text(0.5, 0.5, "no estimate", transform=ax.transAxes, ha="center",
                    color="#888888")
        ax.axhline(0, color="#999999", lw=0.6)
        ax.set_title(f"thruster {i} ({THRUSTER_NAMES[i]})", color=THRUSTER_COLORS[i])
        ax.set_ylabel("thrust loss ΔT [N]")
    for ax in axes[2:]:
        ax.set_xlabel("time [s]")
    return fig


def _binned(x: np.ndarray, y: np.ndarray, bins: int = 12) -> tuple[np.ndarray, ...]:
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 10:
        return np.array([]), np.array([]), np.array([]), np.array([])
    edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
    if len(edges) < 2:
        return np.array([]), np.array([]), np.array([]), np.array([])
    k = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    cx, med, q1, q3 = [], [], [], []
    for b in range(len(edges) - 1):
        m = k == b
        if m.sum() >= 3:
            cx.append(np.median(x[m]))
            med.append(np.median(y[m]))
            q1.append(np.quantile(y[m], 0.25))
            q3.append(np.quantile(y[m], 0.75))
    return np.array(cx), np.array(med), np.array(q1), np.array(q3)


def loss_scatter_figure(frame: pd.DataFrame, estimates: pd.DataFrame | None,
                        column: str, label: str = "estimate") -> Figure:
    """Thrust loss against speed |u| (top) and against commanded thrust (bottom), per
    thruster (the paper's Figs. 23 and 29). Points faint; binned median and quartiles bold."""
    fig = _figure(5.0)
    axes = fig.subplots(2, 4, sharey="col")
    u = _col(frame, "u")
    for i in range(1, 5):
        y = _col(estimates, column.format(i=i))
        for r, (xname, xlabel) in enumerate((("u", "speed |u| [m/s]"),
                                             (f"T_pd_{i}", "commanded thrust [N]"))):
            ax = axes[r, i - 1]
            x = np.abs(u) if (xname == "u" and u is not None) else _col(frame, xname)
            if x is None or y is None:
                ax.text(0.5, 0.5, "not available", transform=ax.transAxes, ha="center",
                        color="#888888")
            else:
                s = thin(len(x), 2500)
                ax.plot(x[s], y[s], ".", ms=2, color=THRUSTER_COLORS[i], alpha=0.18)
                cx, med, q1, q3 = _binned(x, y)
                if len(cx):
                    ax.fill_between(cx, q1, q3, color=THRUSTER_COLORS[i], alpha=0.25, lw=0)
                    ax.plot(cx, med, "-o", ms=3, color=THRUSTER_COLORS[i], lw=1.8,
                            label="binned median")
                ax.set_ylim(*_robust_limits([y], pad=0.1))
            ax.axhline(0, color="#999999", lw=0.6)
            ax.set_xlabel(xlabel)
            if i == 1:
                ax.set_ylabel("thrust loss ΔT [N]")
            if r == 0:
                ax.set_title(f"thruster {i}", color=THRUSTER_COLORS[i])
    fig.suptitle(f"Thrust loss ({label}) against speed and against commanded thrust",
                 fontweight="bold", fontsize=10)
    return fig


# ----------------------------------------------------------------------------- misalignment
def misalignment_figure(frame: pd.DataFrame, estimates: pd.DataFrame | None,
                        slopes: Mapping[str, float | None]) -> Figure:
    """Force/moment error estimate d_hat against the commanded force (one panel per axis),
    the paper's Figs. 24 and 28: misalignment makes the error grow with the command. The line
    is the least-squares fit through the origin over the whole log, ``slopes`` (command ->
    slope, None: none; :meth:`auvlog.report.stream.LogNumbers.slope`); its slope is printed."""
    fig = _figure(2.9)
    axes = fig.subplots(1, 4)
    for ax, (cmd, dh, _act, label) in zip(axes, FORCE_ROWS, strict=True):
        c, d = _col(frame, cmd), _col(estimates, dh)
        if c is None or d is None:
            ax.text(0.5, 0.5, "not available", transform=ax.transAxes, ha="center",
                    color="#888888")
        else:
            s = thin(len(c), 3000)
            ax.plot(c[s], d[s], ".", ms=2, color="#0077BB", alpha=0.2)
            ok = np.isfinite(c) & np.isfinite(d)
            k = slopes.get(cmd)
            if k is not None and ok.any():
                lo, hi = np.percentile(c[ok], [1, 99])
                xx = np.linspace(lo, hi, 2)
                ax.plot(xx, k * xx, color="#222222", lw=1.2)
                ax.text(0.03, 0.95, f"slope {k:+.3f}", transform=ax.transAxes, va="top",
                        fontsize=8)
                ax.set_ylim(*_robust_limits([d[ok]], pad=0.15))
        short = label.split(" [")[0]
        unit = label.split("[")[-1].rstrip("]")
        ax.set_xlabel(f"commanded {short} [{unit}]")
        ax.set_ylabel(f"error estimate [{unit}]")
        ax.set_title(short)
    return fig


def misalignment_params_figure(gamma_deg: np.ndarray, ci_deg: np.ndarray,
                               identifiable: Sequence[bool],
                               prior_deg: np.ndarray | None = None) -> Figure:
    """gamma_1..gamma_8 (deg): estimate with 95 % interval, filled where identifiable, hollow
    and grey where not; the vehicle file's values as open diamonds."""
    fig = _figure(2.6, WIDTH_IN * 0.75)
    ax = fig.add_subplot()
    k = np.arange(1, len(gamma_deg) + 1)
    for i, (g, c, ok) in enumerate(zip(gamma_deg, ci_deg, identifiable, strict=True)):
        color = "#0077BB" if ok else "#aaaaaa"
        ax.errorbar(k[i], g, yerr=c if np.isfinite(c) else 0, fmt="o", color=color,
                    mfc=color if ok else "white", ms=7, capsize=3, lw=1.2)
    if prior_deg is not None:
        ax.plot(k, prior_deg, "D", mfc="none", color="#222222", ms=7, label="vehicle file")
    ax.plot([], [], "o", color="#0077BB", label="identifiable")
    ax.plot([], [], "o", color="#aaaaaa", mfc="white", label="not identifiable")
    ax.axhline(0, color="#999999", lw=0.6)
    ax.set_xticks(k, [f"γ_{i}" for i in k])
    ax.set_ylabel("mounting angle [deg]")
    fin = np.concatenate([gamma_deg[np.isfinite(gamma_deg)],
                          [] if prior_deg is None else prior_deg])
    if len(fin):
        span = max(float(np.max(np.abs(fin))) * 2.0, 1.0)
        ax.set_ylim(-span, span)
    ax.set_title("Thruster mounting angles")
    ax.legend(loc="upper right", ncols=3)
    return fig
