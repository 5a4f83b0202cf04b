"""A quick look at a few channels of any log (like mavgraph): one panel per channel against
time, written as a PNG, an SVG, or an HTML page with the figure inline (opens offline).

Channels are named as :mod:`auvlog.dump` reads the log: a column of a Parquet table (``u``,
``psi``), ``TYPE.field`` of an ArduPilot log (``ATT.Roll``, ``BATTERY_STATUS.voltages[0]``),
``/topic.field`` of an MCAP JSON topic (``/nav/state.twist.u``); ``:`` works in place of the
dot, as in mappings (``ATT:Roll``). A message logged by several instances needs one:
``BARO[1].Alt`` (mixing two barometers is an error, as in ingest).
"""

from __future__ import annotations

import html
import io
import re
from dataclasses import dataclass
from difflib import get_close_matches
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from auvlog.dump import MessageTable
from auvlog.errors import AuvlogError
from auvlog.io import atomic_path

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PLOT_FORMATS = ("png", "svg", "html")


@dataclass
class Series:
    """One channel to plot: ``y`` against ``t`` (s), its unit (empty if unknown)."""

    name: str
    t: np.ndarray
    y: np.ndarray
    unit: str

    def summary(self) -> dict[str, float | int | str]:
        """Name, unit, finite samples, min and max (the ``plot --json`` entry)."""
        ok = np.isfinite(self.y)
        return {"name": self.name, "unit": self.unit, "samples": int(ok.sum()),
                "min": float(self.y[ok].min()), "max": float(self.y[ok].max())}


def _split(spec: str, tables: dict[str, MessageTable]
           ) -> tuple[MessageTable, str | None, str] | None:
    """``(table, instance or None, column)`` named by ``spec``, or None."""
    if list(tables) == ["table"]:
        return tables["table"], None, spec
    for name in sorted(tables, key=len, reverse=True):
        m = re.match(re.escape(name) + r"(?:\[([^\]]+)\])?[.:](.+)", spec)
        if m:
            return tables[name], m.group(1), m.group(2)
    return None


def pick_series(tables: list[MessageTable], channels: list[str], path: str | Path) -> list[Series]:
    """The ``channels`` of a log's tables; an unknown channel, a text field or one without a
    finite sample is an error naming the log and the channel."""
    by_name = {t.name: t for t in tables}
    known = [c if n == "table" else f"{n}.{c}" for n, t in by_name.items()
             for c in t.frame.columns if c != "timestamp"]
    out = []
    for spec in channels:
        hit = _split(spec, by_name)
        if hit is None or hit[2] not in hit[0].frame or hit[2] == "timestamp":
            near = get_close_matches(spec, known, n=3)
            hint = f"; did you mean {', '.join(near)}?" if near else ""
            raise AuvlogError(f"no channel {spec!r} in the log{hint}", path=path, field=spec)
        table, inst, col = hit
        frame, found = table.frame, table.instances()
        if inst is not None and inst not in found:
            raise AuvlogError(f"no instance {inst!r} of {table.name} (instances: "
                              f"{', '.join(found) or 'none'})", path=path, field=spec)
        if inst is None and len(found) > 1:
            raise AuvlogError(f"{table.name} has instances {', '.join(found)}: pick one, e.g. "
                              f"{table.name}[{found[-1]}].{col}", path=path, field=spec)
        if inst is not None:
            frame = frame[table.instance_keys() == inst]
        try:
            y = frame[col].to_numpy(dtype=float)
        except (TypeError, ValueError):
            raise AuvlogError("not a numeric channel", path=path, field=spec) from None
        if not np.isfinite(y).any():
            raise AuvlogError("no finite sample to plot", path=path, field=spec)
        t = frame["timestamp"].to_numpy(dtype=float)
        out.append(Series(spec, t, y, table.units.get(col, "")))
    return out


def quick_look(series: list[Series], title: str, time_label: str = "time [s]",
               t0: float = 0.0) -> Figure:
    """One panel per series against ``t - t0``, sharing the time axis; units on the y labels."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 1.2 + 1.8 * len(series)), layout="constrained")
    axes = fig.subplots(len(series), 1, sharex=True, squeeze=False)[:, 0]
    for ax, s in zip(axes, series, strict=True):
        ax.plot(s.t - t0, s.y, lw=0.9)
        ax.set_ylabel(f"{s.name} [{s.unit}]" if s.unit else s.name)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(time_label)
    fig.suptitle(title)
    return fig


def write_plot(fig: Figure, out: str | Path, title: str) -> Path:
    """Write ``fig`` by ``out``'s suffix: ``.png``, ``.svg``, or ``.html`` (inline SVG)."""
    out = Path(out)
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in PLOT_FORMATS:
        raise AuvlogError(f"unknown plot format {out.suffix!r}: use .html, .png or .svg",
                          path=out)
    with atomic_path(out) as tmp:
        if fmt == "html":
            buf = io.StringIO()
            fig.savefig(buf, format="svg")
            svg = buf.getvalue()
            svg = svg[svg.index("<svg"):]
            tmp.write_text(f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>"
                           f"{html.escape(title)}</title></head>\n<body>\n{svg}\n</body></html>\n",
                           encoding="utf-8")
        else:
            fig.savefig(tmp, format=fmt, dpi=110)
    return out
