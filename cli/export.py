"""``auvlog export``: a table as CSV or JSON MCAP, with Foxglove and PlotJuggler layouts."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from auvlog.io import check_outputs
from auvlog_cli.common import echo, echo_json, handle_errors, naming
from auvlog_cli.helpfmt import Command


class To(StrEnum):
    csv = "csv"
    mcap = "mcap"


def export_cmd(
    log: Annotated[Path, typer.Argument(help="Parquet table (from ingest, or replay results).")],
    to: Annotated[To, typer.Option("--to", help="csv (headers like u[m/s], a time_utc column) "
                                   "or mcap (JSON, opens in Foxglove and PlotJuggler).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output file.")],
    topic_prefix: Annotated[str, typer.Option(
        "--topic-prefix", help="MCAP topics under this prefix (/trial2/nav, ...), so that "
        "several trials open side by side.")] = "/auvlog",
    layouts: Annotated[bool, typer.Option(
        "--layouts/--no-layouts", help="Also write <out>.foxglove.json (MCAP) and "
        "<out>.plotjuggler.xml beside the export.")] = True,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object: the files, "
                                          "topics or columns.")] = False,
) -> None:
    """Export a table as CSV or JSON-encoded MCAP, with Foxglove and PlotJuggler layouts."""
    from auvlog.ingest.export import export_table

    check_outputs({"--out": out}, (log,))
    with naming(log):
        res = export_table(log, to.value, out, topic_prefix=topic_prefix, layouts=layouts)
    if as_json:
        echo_json({"log": str(log), **res.to_dict()})
        return
    echo(f"{log} -> {out}: {res.rows} rows, " + (
        f"{len(res.topics)} topics ({', '.join(t['topic'] for t in res.topics)})"
        if res.topics else f"{len(res.columns)} columns"))
    for path in res.layouts:
        echo(f"wrote {path}")


def register(app: typer.Typer) -> None:
    """Add the ``export`` command."""
    app.command("export", cls=Command)(handle_errors(export_cmd))
