"""``auvlog export``: a table as CSV or JSON MCAP for Foxglove and PlotJuggler."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from auvlog_cli.common import handle_errors
from auvlog_cli.helpfmt import Command


class To(StrEnum):
    csv = "csv"
    mcap = "mcap"


def export_cmd(
    log: Annotated[Path, typer.Argument(help="Parquet table (from ingest, or replay results).")],
    to: Annotated[To, typer.Option("--to", help="csv (headers like u[m/s]) or mcap "
                                   "(JSON, opens in Foxglove and PlotJuggler).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output file.")],
) -> None:
    """Export a table as CSV or JSON-encoded MCAP."""
    from auvlog.ingest.export import export_table

    export_table(log, to.value, out)
    typer.echo(f"{log} -> {out}")


def register(app: typer.Typer) -> None:
    """Add the ``export`` command."""
    app.command("export", cls=Command)(handle_errors(export_cmd))
