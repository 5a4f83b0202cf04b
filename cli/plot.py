"""``auvlog plot``: a quick look at a few channels of any log, as HTML, PNG or SVG."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated

import typer

from auvlog_cli.common import echo, echo_json, handle_errors
from auvlog_cli.helpfmt import Command


def plot_cmd(
    log: Annotated[Path, typer.Argument(help="Parquet table, MCAP (JSON topics) or ArduPilot "
                                        ".BIN / .tlog; no mapping needed.")],
    channels: Annotated[list[str], typer.Argument(
        metavar="CHANNEL...", help="Channels: u psi (a table), ATT.Roll, BARO[1].Alt "
        "(ArduPilot), /nav/state.twist.u (MCAP).")],
    out: Annotated[Path | None, typer.Option(
        "--out", "-o", help="FILE.html (inline SVG, opens offline), .png or .svg; default "
        "<LOG stem>.html in the current folder.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object: the file and "
                                          "each channel's samples and range.")] = False,
) -> None:
    """Plot channels of a log against time, one panel each (a quick look, like mavgraph)."""
    import numpy as np

    from auvlog.dump import message_tables
    from auvlog.ingest import sniff_format
    from auvlog.plot import pick_series, quick_look, write_plot

    fmt = sniff_format(log)
    # ArduPilot: read only the message types named (TYPE.field)
    wanted = sorted({re.split(r"[.:\[]", c)[0] for c in channels}) \
        if fmt in ("dataflash", "tlog") else None
    tables, cut = message_tables(log, wanted)
    series = pick_series(tables, channels, log)
    t0, label = 0.0, "t [s]"
    if fmt == "dataflash":
        label = "time since boot [s]"
    elif fmt in ("tlog", "mcap"):
        t0 = min(float(np.nanmin(s.t)) for s in series)
        label = f"time since {datetime.fromtimestamp(t0, UTC).isoformat(timespec='seconds')} [s]"
    out = out or Path(f"{log.stem}.html")
    path = write_plot(quick_look(series, log.name, label, t0), out, f"{log.name}: "
                      + ", ".join(channels))
    if as_json:
        echo_json({"log": str(log), "out": str(path), "truncated": cut,
                   "channels": [s.summary() for s in series]})
        return
    if cut:
        echo(f"warning: {log}: {cut}; the messages before the cut were plotted", err=True)
    typer.echo(str(path))


def register(app: typer.Typer) -> None:
    """Add the ``plot`` command."""
    app.command("plot", cls=Command)(handle_errors(plot_cmd))
