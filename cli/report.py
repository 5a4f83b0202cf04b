"""``auvlog report``: the post-mission report, one self-contained HTML page (or a PDF)."""

from __future__ import annotations

import time
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from auvlog_cli.common import echo, echo_json, handle_errors, note
from auvlog_cli.helpfmt import Command


class Format(StrEnum):
    html = "html"
    pdf = "pdf"


def register(app: typer.Typer) -> None:
    """Add ``report`` to the main application."""
    app.command("report", cls=Command)(report)


@handle_errors
def report(
    log: Annotated[Path, typer.Argument(help="Log: canonical Parquet, or CSV/MCAP (mapping "
                                        "from --map, else <stem>.map.toml beside it).")],
    vehicle: Annotated[Path | None, typer.Option("--vehicle", help="Vehicle TOML (default: "
                                                 "the bundled AUV-R).")] = None,
    tank: Annotated[Path | None, typer.Option("--tank", help="Tank (bollard) test to fit the "
                                              "thrust curve from.")] = None,
    out: Annotated[Path, typer.Option("--out", help="Report file to write.")] = Path(
        "report.html"),
    format: Annotated[Format | None, typer.Option("--format", help="html or pdf (default: "
                                                  "from --out's suffix, else html).")] = None,
    map_: Annotated[Path | None, typer.Option("--map", help="Mapping of a raw log.")] = None,
    tank_map: Annotated[Path | None, typer.Option("--tank-map", help="Mapping of the tank "
                                                  "file.")] = None,
    smoother: Annotated[bool, typer.Option("--smoother/--no-smoother", help="Run the offline "
                                           "loss smoother in the replay.")] = True,
    compare_params: Annotated[Path | None, typer.Option(
        "--compare-params", help="Another ArduPilot log (.BIN or .tlog) of the vehicle: the "
        "Parameters section lists those that differ from it.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress lines.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object: the file, "
                                          "its sections and warnings.")] = False,
) -> None:
    """Write the post-mission report of LOG and print its path."""
    from auvlog.io import check_outputs
    from auvlog.report import build_report, write_report

    check_outputs({"--out": out}, (log, vehicle, tank, map_, tank_map, compare_params))
    fmt = format.value if format is not None else ("pdf" if out.suffix.lower() == ".pdf"
                                                   else "html")
    t0 = time.perf_counter()

    def progress(message: str, step: int, total: int) -> None:
        if not quiet:
            note(f"[{step}/{total}] {message} ({time.perf_counter() - t0:.1f} s)")

    rep = build_report(log, vehicle, tank, progress, mapping=map_, tank_mapping=tank_map,
                       smoother=smoother, compare_params=compare_params)
    if not quiet:
        note(f"writing {fmt}")
    path = write_report(rep, out, format=fmt)
    if as_json:
        echo_json({"out": str(path), "format": fmt, "title": rep.title, "source": rep.source,
                   "sections": [{"key": s.key, "title": s.title, "status": s.status}
                                for s in rep.sections],
                   "warnings": [{"level": w.level, "message": w.message, "section": w.section}
                                for w in rep.warnings]})
        return
    for w in rep.warnings:
        if w.level == "warning" and not quiet:
            echo(f"warning: {w.message}", err=True)
    echo(str(path))
