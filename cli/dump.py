"""``auvlog dump``: a log's messages as CSV or Parquet tables, no mapping needed."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from auvlog_cli.common import echo, echo_json, handle_errors
from auvlog_cli.helpfmt import Command


class To(StrEnum):
    csv = "csv"
    parquet = "parquet"


def dump_cmd(
    log: Annotated[Path, typer.Argument(help="MCAP (JSON topics), ArduPilot .BIN / .tlog or "
                                        "Parquet.")],
    out: Annotated[Path, typer.Option(
        "--out", "-o", help="A folder for one file per message type or topic (ATT.csv, "
        "nav.state.csv), or FILE.csv for one table.")],
    msg: Annotated[list[str] | None, typer.Option(
        "--msg", metavar="TYPE", help="Only this message type or topic (ATT, BATTERY_STATUS, /nav/state); "
        "repeat for more. Default: all.")] = None,
    to: Annotated[To, typer.Option("--to", help="csv (headers like Roll[deg]) or parquet.")
                  ] = To.csv,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object: the tables "
                                          "and files written.")] = False,
) -> None:
    """Dump every message of a log as tables, one per message type or topic (like mavlogdump
    or ulog2csv); fields flattened, arrays as name[k]."""
    from auvlog.dump import dump_tables, message_tables

    tables, cut = message_tables(log, msg)
    paths = dump_tables(tables, out, to.value)
    if as_json:
        echo_json({"log": str(log), "out": str(out), "format": to.value, "truncated": cut,
                   "tables": [{"name": t.name, "rows": len(t.frame),
                               "columns": list(t.frame.columns), "path": str(p)}
                              for t, p in zip(tables, paths, strict=True)]})
        return
    if cut:
        echo(f"warning: {log}: {cut}; the messages before the cut were dumped", err=True)
    for t, p in zip(tables, paths, strict=True):
        typer.echo(f"{t.name}: {len(t.frame)} rows x {t.frame.shape[1]} columns -> {p}")


def register(app: typer.Typer) -> None:
    """Add the ``dump`` command."""
    app.command("dump", cls=Command)(handle_errors(dump_cmd))
