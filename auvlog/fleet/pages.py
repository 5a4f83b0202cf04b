"""Self-contained HTML pages of the fleet layer: campaign ITAE distributions and thruster
trends. Figures are PNG embedded as base64 ``data:`` URIs, CSS inline, no script and no
external reference: the pages open offline in any browser."""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from auvlog.io import atomic_write_text
from auvlog.report.html import figure_png

CSS = """
body { margin: 0 auto; max-width: 1100px; padding: 16px 20px 48px; color: #1d2329;
  font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; }
h1 { font-size: 23px; } h2 { font-size: 18px; margin-top: 26px; }
table { border-collapse: collapse; margin: 8px 0 14px; font-size: 13.5px;
  font-variant-numeric: tabular-nums; }
th, td { border-bottom: 1px solid #d9dee3; padding: 3px 10px; text-align: left; }
th { background: #eef1f4; } td.num { text-align: right; }
.flag { color: #b3261e; font-weight: 600; } .muted { color: #5f6b76; font-size: 13px; }
img { max-width: 100%; border: 1px solid #d9dee3; border-radius: 4px; }
"""
COLORS = {"smc": "#1f77b4", "ssc": "#ff7f0e", "smc-dob": "#2ca02c"}
TREND_UNITS = {"C_n": "N/(rev/s)^2", "K_1": "N m/(rev/s)^2", "tau": "s", "loss_per_thrust": "-"}
MAX_TICK_LABELS = 30


def _img(fig: Figure, alt: str) -> str:
    data = base64.b64encode(figure_png(fig)).decode("ascii")
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></figure>'


def _fmt(v: Any) -> str:
    if isinstance(v, float | np.floating):
        return "-" if not math.isfinite(v) else f"{v:.4g}"
    return html.escape(str(v))


def _table(frame: pd.DataFrame, flag: str | None = None) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in frame.columns)
    body = []
    for r in frame.itertuples(index=False):
        cls = ' class="flag"' if flag is not None and getattr(r, flag) else ""
        cells = "".join(
            f'<td class="num">{_fmt(v)}</td>' if isinstance(v, float | int | np.number)
            and not isinstance(v, bool) else f"<td>{_fmt(v)}</td>" for v in r)
        body.append(f"<tr{cls}>{cells}</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _page(title: str, subtitle: str, parts: list[str]) -> str:
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>"
            f"{html.escape(title)}</title><style>{CSS}</style></head><body><h1>"
            f"{html.escape(title)}</h1><p class=\"muted\">{html.escape(subtitle)}</p>"
            + "".join(parts) + "</body></html>\n")


def _log_ticks(lo: float, hi: float) -> tuple[list[float], list[str]]:
    """Round ticks for a log axis over [lo, hi] (> 0): 1, 2, 5 x 10^k (only 10^k over many
    decades), else three 2-digit values across a narrow span; with their labels."""
    k0, k1 = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    inside = [(m, m * 10.0 ** k) for k in range(k0, k1 + 1) for m in (1, 2, 5)
              if lo <= m * 10.0 ** k <= hi]
    ticks = [v for _, v in inside]
    if len(ticks) > 6:
        ticks = [v for m, v in inside if m == 1]
        ticks = ticks[::math.ceil(len(ticks) / 6)]
    if len(ticks) < 2:
        ticks = sorted({float(f"{v:.2g}") for v in np.geomspace(lo, hi, 5)[1:-1]})
    return ticks, [f"{v:,.0f}" if v >= 100 else f"{v:.3g}" for v in ticks]


def campaign_figure(frame: pd.DataFrame, axis_units: dict[str, str]) -> Figure:
    """Per axis (``axis_units``: axis -> unit of its ITAE), the ITAE distribution of each
    controller over the draws that held control (histograms on logarithmic bins, round
    ticks whatever the span); the legend says how many draws held and how many lost
    control."""
    fig = Figure(figsize=(11, 6.5))
    axes = fig.subplots(2, 2)
    ok = frame["lost_control_at_s"].isna() & frame["error"].isna()
    held = frame[ok]
    label = {ctl: f"{ctl}: {int(g.sum())} held, {int(len(g) - g.sum())} lost"
             for ctl, g in ok.groupby(frame["controller"], sort=False)}
    for ax, a in zip(axes.ravel(), axis_units, strict=True):
        col = held[f"itae_{a}"].to_numpy(dtype=float)
        col = col[np.isfinite(col) & (col > 0)]
        if col.size:
            lo, hi = np.log10(col.min()), np.log10(col.max())
            bins = np.logspace(lo - 0.05, hi + 0.05, 25)
            for ctl, g in held.groupby("controller", sort=False):
                x = g[f"itae_{a}"].to_numpy(dtype=float)
                ax.hist(x[np.isfinite(x) & (x > 0)], bins=bins, alpha=0.55, label=label[ctl],
                        color=COLORS.get(str(ctl)))
            ax.set_xscale("log")
            # matplotlib labels the minor ticks of a narrow log axis, and they overlap
            ax.set_xticks(*_log_ticks(bins[0], bins[-1]))
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_title(f"ITAE {a}")
        ax.set_xlabel(f"ITAE [{axis_units[a]}]")
        ax.set_ylabel("draws")
    axes[0, 0].legend()
    fig.tight_layout()
    return fig


def campaign_page(frame: pd.DataFrame, summary: pd.DataFrame, axis_units: dict[str, str],
                  meta: dict[str, Any], out: str | Path) -> Path:
    """Write the campaign summary page: distributions, the quantile table (``summary``),
    the settings (``meta``)."""
    settings = pd.DataFrame({"setting": list(meta), "value": [str(v) for v in meta.values()]})
    text = _page(
        f"Campaign {meta['campaign']}: ITAE over {meta['draws']} draws",
        f"scenario {meta['scenario']}, {meta['duration_s']:g} s, controllers "
        f"{meta['controllers']}; ITAE (eq. 54) of the draws that held control",
        ["<h2>Distributions</h2>", _img(campaign_figure(frame, axis_units), "ITAE distributions"),
         "<h2>Quantiles</h2>", _table(summary),
         "<h2>Settings</h2>", _table(settings)])
    return atomic_write_text(out, text)


def trend_figure(series: pd.DataFrame, changes: pd.DataFrame) -> Figure:
    """One panel per quantity, one line per thruster over the missions, with 95 % intervals;
    a flagged change marked at the mission where it starts."""
    present = set(series["quantity"])
    quantities = [q for q in TREND_UNITS if q in present] + sorted(present - set(TREND_UNITS))
    fig = Figure(figsize=(11, 2.6 * max(len(quantities), 1)))
    axes = np.atleast_1d(fig.subplots(max(len(quantities), 1), 1, sharex=True))
    for ax, q in zip(axes, quantities, strict=False):
        for th, g in series[series["quantity"] == q].groupby("thruster"):
            x = g["index"].to_numpy()
            y = g["value"].to_numpy(dtype=float)
            line = ax.plot(x, y, "o-", ms=3, label=f"thruster {th}")[0]
            ax.fill_between(x, g["ci_lo"].to_numpy(dtype=float), g["ci_hi"].to_numpy(dtype=float),
                            color=line.get_color(), alpha=0.15)
            hit = changes[(changes["quantity"] == q) & (changes["thruster"] == th)
                          & changes["flagged"]]
            for k in hit["start_index"]:
                ax.axvline(k - 0.5, color=line.get_color(), ls="--")
        ax.set_ylabel(f"{q} [{TREND_UNITS.get(q, '?')}]")
        ax.legend(fontsize=8, ncol=4)
    names = series[["index", "name"]].drop_duplicates().sort_values("index")
    if len(names) <= MAX_TICK_LABELS:
        axes[-1].set_xticks(names["index"].to_numpy(), names["name"].tolist(), rotation=45,
                            ha="right", fontsize=8)
    axes[-1].set_xlabel("mission (in order of start time)")
    fig.tight_layout()
    return fig


def trend_page(vehicle: str, series: pd.DataFrame, changes: pd.DataFrame, note: str,
               out: str | Path) -> Path:
    """Write the trend page: the figure, the change-detection table, the missions."""
    missions = series[["index", "name", "start_utc"]].drop_duplicates().sort_values("index")
    text = _page(f"Thruster trends of {vehicle}", note,
                 ["<h2>Across missions</h2>", _img(trend_figure(series, changes), "trends"),
                  "<h2>Change detection</h2>", _table(changes, flag="degrading"),
                  "<h2>Missions</h2>", _table(missions)])
    return atomic_write_text(out, text)
