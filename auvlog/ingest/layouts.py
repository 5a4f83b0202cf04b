"""Foxglove and PlotJuggler layouts for an ``auvlog export``: a starting set of plots (speed,
heading, depth against their set-points; thruster speeds; loss and disturbance estimates),
the 3D track and the warnings, with only the series the export holds."""

from __future__ import annotations

import json
import re
from typing import Any
from xml.sax.saxutils import quoteattr

PLOTS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("speed [m/s]", (("nav", "u"), ("setpoints", "u_d"))),
    ("heading [rad]", (("nav", "psi"), ("setpoints", "psi_d"))),
    ("depth [m]", (("nav", "z"), ("setpoints", "z_d"))),
    ("thruster speed [rev/s]", (("thrusters", r"n_\d"),)),
    ("thrust loss [N]", (("replay/loss", r"loss_(hat|smooth|true)_\d"), ("truth", r"loss_true_\d"))),
    ("disturbance [N, N*m]", (("replay/wrench", r"d_hat_\d|b_\w_smooth"),)),
)
"""Plot title -> (topic suffix, field pattern) series."""
MAX_FALLBACK_SERIES = 8
"""A table without any of those series gets one plot of its first columns."""


def base_link(prefix: str) -> str:
    """The vehicle's frame in the track's transforms: ``/trial2`` -> ``trial2/base_link``."""
    return f"{prefix.strip('/')}/base_link"


def _series(fields: dict[str, list[str]], prefix: str) -> list[tuple[str, list[tuple[str, str]]]]:
    """``(title, [(topic, field), ...])`` of the plots whose series exist."""
    out = []
    for title, wanted in PLOTS:
        found = [(f"{prefix}/{suffix}", f) for suffix, pattern in wanted
                 for f in fields.get(f"{prefix}/{suffix}", []) if re.fullmatch(pattern, f)]
        if found:
            out.append((title, found))
    if not out:  # none of the usual series: the first few columns
        first = [(topic, f) for topic, names in fields.items() for f in names if f != "t"]
        out.append(("series", first[:MAX_FALLBACK_SERIES]))
    return out


def _mosaic(ids: list[str], direction: str = "column") -> Any:
    if len(ids) == 1:
        return ids[0]
    half = (len(ids) + 1) // 2
    other = "row" if direction == "column" else "column"
    return {"direction": direction, "first": _mosaic(ids[:half], other),
            "second": _mosaic(ids[half:], other), "splitPercentage": 50}


def foxglove_layout(topics: list[dict[str, Any]], prefix: str) -> str:
    """A Foxglove layout (JSON, import it in Foxglove: Layouts -> Import) for an MCAP export."""
    fields = {t["topic"]: t["fields"] for t in topics if not t["schema"].startswith("foxglove.")}
    config: dict[str, Any] = {}
    for k, (title, series) in enumerate(_series(fields, prefix)):
        config[f"Plot!auvlog{k}"] = {
            "title": title, "showLegend": True, "xAxisVal": "timestamp",
            "paths": [{"value": f"{topic}.{f}", "enabled": True, "timestampMethod": "receiveTime"}
                      for topic, f in series]}
    names = {t["topic"] for t in topics}
    if f"{prefix}/pose" in names:
        config["3D!auvlog"] = {"followTf": base_link(prefix),
                               "topics": {f"{prefix}/pose": {"visible": True}}}
    if f"{prefix}/log" in names:
        config["RosOut!auvlog"] = {"topicToRender": f"{prefix}/log"}
    return json.dumps({"configById": config, "globalVariables": {}, "userNodes": {},
                       "playbackConfig": {"speed": 1.0}, "layout": _mosaic(list(config))},
                      indent=2)


def plotjuggler_layout(data_file: str, fields: dict[str, list[str]], prefix: str,
                       headers: dict[str, str] | None = None) -> str:
    """A PlotJuggler layout (XML, File -> Load layout) for an export's topics ``fields``
    (topic -> fields): MCAP series are ``topic/field``; with ``headers`` (column -> CSV
    header) a CSV export's, named by their headers (``u[m/s]``, time axis ``t[s]``)."""
    plots = [(title, [headers[f] if headers else f"{topic}/{f}" for topic, f in series])
             for title, series in _series(fields, prefix)]
    areas = "".join(
        f'     <DockArea name={quoteattr(title)}>\n'
        '      <plot mode="TimeSeries" style="Lines">\n'
        + "".join(f"       <curve name={quoteattr(c)}/>\n" for c in curves)
        + "      </plot>\n     </DockArea>\n"
        for title, curves in plots)
    sizes = ";".join([f"{1 / max(len(plots), 1):.4f}"] * len(plots))
    loader = ('   <plugin ID="DataLoad MCAP"/>\n' if headers is None else
              '   <plugin ID="DataLoad CSV">\n    <default time_axis="t[s]"/>\n   </plugin>\n')
    return ("<?xml version='1.0' encoding='UTF-8'?>\n<root>\n"
            ' <tabbed_widget name="Main Window" parent="main_window">\n'
            '  <Tab containers="1" tab_name="auvlog">\n   <Container>\n'
            f'    <DockSplitter orientation="-" count="{len(plots)}" sizes="{sizes}">\n'
            f"{areas}    </DockSplitter>\n   </Container>\n  </Tab>\n"
            '  <currentTabIndex index="0"/>\n </tabbed_widget>\n'
            ' <use_relative_time_offset enabled="1"/>\n'
            f" <previouslyLoaded_Datafiles>\n  <fileInfo filename={quoteattr(data_file)} "
            f'prefix="">\n{loader}  </fileInfo>\n </previouslyLoaded_Datafiles>\n</root>\n')
