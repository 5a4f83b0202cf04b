"""The report as a document: sections of text, tables and figures, and the notices that
matter; number formatting for its tables. No analysis and no I/O here (:mod:`auvlog.report.build`
fills it, :mod:`auvlog.report.html` renders it)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from matplotlib.figure import Figure

Level = Literal["warning", "missing", "info"]


SECTIONS = (
    ("summary", "Mission summary"),
    ("quality", "Data quality"),
    ("tracking", "Tracking"),
    ("forces", "Forces and moments"),
    ("loss", "Thrust loss"),
    ("misalignment", "Thruster misalignment"),
    ("constants", "Fitted thruster constants"),
    ("rerun", "Controller rerun: smc, ssc, smc-dob"),
)
"""Section keys and titles, in page order."""


@dataclass
class Table:
    """A small table: header and rows of already formatted cells."""

    columns: list[str]
    rows: list[list[str]]
    caption: str = ""
    highlight: set[tuple[int, int]] = field(default_factory=set)  # (row, col) to emphasise
    collapsed: bool = False  # long tables (every parameter): folded under their caption


@dataclass
class ReportFigure:
    """One figure and its caption (what to look at). ``interactive``: a Bokeh plot of the
    same data (:mod:`auvlog.report.interactive`) the HTML page shows instead; the PDF
    always has ``figure``."""

    figure: Figure
    caption: str
    interactive: Any = None


@dataclass
class Notice:
    """Something the reader must know: a warning, a missing input, or a note."""

    level: Level
    message: str
    section: str = ""


@dataclass
class Section:
    """One part of the page. ``status`` is ok, partial (some inputs missing) or missing."""

    key: str
    title: str
    status: Literal["ok", "partial", "missing"] = "ok"
    text: list[str] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    figures: list[ReportFigure] = field(default_factory=list)
    notes: list[Notice] = field(default_factory=list)

    def mark_missing(self, message: str) -> Section:
        """Mark the section missing, saying why in a note under it; returns the section."""
        self.status = "missing"
        self.notes.append(Notice("missing", message, self.key))
        return self


@dataclass
class Report:
    """The post-mission report: warnings first, then the sections in :data:`SECTIONS` order."""

    title: str
    source: str
    generated_utc: str
    warnings: list[Notice]
    sections: list[Section]
    metadata: dict[str, Any] = field(default_factory=dict)

    def section(self, key: str) -> Section:
        """The section with this key (KeyError if absent)."""
        for s in self.sections:
            if s.key == key:
                return s
        raise KeyError(key)

    def figures(self) -> list[Figure]:
        """Every matplotlib figure in page order."""
        return [f.figure for s in self.sections for f in s.figures]

    def close(self) -> None:
        """Drop the figures (frees memory once written)."""
        for s in self.sections:
            s.figures.clear()


def fmt(v: Any, digits: int = 4) -> str:
    """A number for a table: significant digits, thousands separated (3 significant digits
    in e-notation from 1e9 on); '-' for NaN/None."""
    if v is None:
        return "–"
    if isinstance(v, str):
        return v
    if isinstance(v, int | np.integer) and not isinstance(v, bool):
        return f"{int(v):,}"
    x = float(v)
    if not math.isfinite(x):
        return "–"
    if x == 0:
        return "0"
    mag = math.floor(math.log10(abs(x)))
    if mag >= 9:
        return f"{x:.3g}"
    if mag >= digits:
        return f"{x:,.0f}"
    dec = max(digits - 1 - mag, 0)
    return f"{x:,.{dec}f}"


def fmt_duration(s: float) -> str:
    """'15 min 02 s' style."""
    s = float(s)
    h, rem = divmod(round(s), 3600)
    m, sec = divmod(rem, 60)
    if h:
        return f"{h} h {m:02d} min {sec:02d} s"
    if m:
        return f"{m} min {sec:02d} s"
    return f"{s:.1f} s"


def fmt_ci(ci: Any) -> str:
    if ci is None:
        return "–"
    lo, hi = ci
    return f"[{fmt(lo)}, {fmt(hi)}]"


def report_summary(report: Report) -> dict[str, Any]:
    """A JSON-able digest: section statuses and the warnings (for logs and tests)."""
    return {
        "title": report.title,
        "sections": {s.key: s.status for s in report.sections},
        "warnings": [dataclasses.asdict(w) for w in report.warnings],
        "figures": sum(len(s.figures) for s in report.sections),
    }
