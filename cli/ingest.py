"""``auvlog ingest`` and ``auvlog info``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from auvlog.io import check_outputs
from auvlog_cli.common import echo, echo_json, handle_errors, naming, sanitize
from auvlog_cli.helpfmt import Command

_PROGRESS_MIN_BYTES = 32 << 20


def _progress(path: Path):
    """A stderr progress bar for large files, or None."""
    try:
        size = path.stat().st_size
    except OSError:
        return None, None
    if size < _PROGRESS_MIN_BYTES or not sys.stderr.isatty():
        return None, None
    bar = typer.progressbar(length=size, label=sanitize(f"reading {path.name}"),
                           file=sys.stderr)
    state = {"done": 0}

    def update(done: int, total: int) -> None:
        bar.update(done - state["done"])
        state["done"] = done

    return bar, update


def ingest_cmd(
    log: Annotated[Path, typer.Argument(
        help="CSV, MCAP or ArduPilot (DataFlash .BIN, MAVLink .tlog) log file.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output canonical Parquet table.")],
    map_: Annotated[Path | None, typer.Option(
        "--map", "-m", help="TOML channel mapping (see docs/log-schema.md). Optional for CSVs "
        "with canonical headers like u[m/s] and for MCAPs with canonical JSON fields; "
        "ArduPilot logs: docs/examples/ardusub-bin.map.toml, ardusub-tlog.map.toml.")] = None,
    rate: Annotated[float | None, typer.Option(
        "--rate", help="Resample onto a uniform time base at this rate, Hz (MCAP and "
        "ArduPilot default: the fastest mapped topic; CSV default: its own timestamps).")] = None,
    strict: Annotated[bool, typer.Option(
        "--strict", help="Fail (exit 2) on any quality problem instead of reporting it.")] = False,
    vehicle: Annotated[Path | None, typer.Option(
        "--vehicle", help="Vehicle TOML for the thruster speed limit (default: AUV-R).")] = None,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print one JSON object: the table and its quality report.")] = False,
) -> None:
    """Turn a field log into the canonical, unit-checked table with a quality report."""
    from auvlog.ingest import ingest_to_parquet

    check_outputs({"--out": out}, (log, map_, vehicle))
    bar, update = _progress(log)
    kwargs: dict[str, Any] = {"mapping": map_, "rate_hz": rate, "strict": strict,
                              "vehicle": vehicle, "progress": update}
    with naming(log):
        if bar is None:
            result = ingest_to_parquet(log, out, **kwargs)
        else:
            with bar:
                result = ingest_to_parquet(log, out, **kwargs)
    q = result.quality
    frame = result.frame
    duration = float(frame["t"].iloc[-1]) if len(frame) else 0.0
    if as_json:
        from auvlog.units import display_unit

        echo_json({"log": str(log), "out": str(out), "rows": len(frame),
                   "channels": {c: display_unit(result.units[c]) for c in frame.columns},
                   "duration_s": duration, "start_time_utc": result.metadata["start_time_utc"],
                   "rate_hz": result.metadata["rate_hz"], "quality": q.to_dict()})
        return
    echo(f"{log} -> {out}: {len(frame)} rows x {frame.shape[1] - 1} channels, "
               f"{duration:.3f} s, start {result.metadata['start_time_utc'] or 'unknown'}, "
               f"rate {result.metadata['rate_hz'] or 'as logged'}")
    echo(f"quality: {q.rows_read} rows read; " + ("; ".join(q.problems) or "no problems"))
    for reason, n in q.bad_data_detail.items():
        echo(f"  {reason}: {n}")
    for a, b in q.gaps[:10]:
        echo(f"  gap {a:.3f} .. {b:.3f} s")


def _dropped(stream: dict[str, Any]) -> str:
    """``, 3 dropped`` for a stream that lost messages, ``, irregular`` if not countable."""
    if stream.get("regular") is False:
        return ", irregular"
    return f", {stream['dropped']} dropped" if stream.get("dropped") else ""


def _print_info(d: dict[str, Any]) -> None:
    echo(f"{d['path']} ({d['format']})")
    if d["format"] == "mcap":
        echo(f"  library {d['library']!r}, profile {d['profile']!r}, {d['messages']} "
                   f"messages, {d['duration_s']:.3f} s, start {d['start_time_utc'] or 'unknown'}")
        if d["truncated"]:
            echo(f"  {d['truncated']}")
        for t in d["topics"]:
            echo(f"  {t['topic']:<28} {t['type']:<34} {t['message_encoding']:<5} "
                       f"{t['messages']:>8} msgs {t['rate_hz']:>9.3f} Hz{_dropped(t)}")
    elif d["format"] in ("dataflash", "tlog"):
        _print_ardupilot(d)
    elif d["format"] == "parquet":
        from auvlog.units import display_unit

        echo(f"  {d['rows']} rows, {d['duration_s']:.3f} s at {d['rate_hz']} Hz, start "
                   f"{d['start_time_utc'] or 'unknown'}, source {d['source']}")
        for c in d["channels"]:
            echo(f"  {c['name']:<12} {display_unit(c['unit']):<8} {c['valid']:>8} valid "
                       f"{c['missing']:>6} missing")
        q = d.get("quality") or {}
        echo("  quality: " + ("; ".join(q.get("problems", [])) or "no problems"))
        for a, b in d["gaps"][:10]:
            echo(f"  gap {a:.3f} .. {b:.3f} s")
    else:
        echo(f"  {d['rows']} rows, columns: {', '.join(d['columns'])}")


def _print_ardupilot(d: dict[str, Any]) -> None:
    start = d["start_time_utc"] or "unknown (no GPS time)"
    echo(f"  firmware {d['firmware'] or 'unknown'!s}"
               + (f", frame {d['frame']}" if d.get("frame") else "")
               + f", {d['messages']} messages of {d['types']} types, {d['duration_s']:.3f} s, "
               f"start {start}; time: {d['time']}")
    bad = d["bad_data"]
    echo(f"  corrupt records (BAD_DATA): {bad}"
               + "".join(f"; {k} {v}" for k, v in (d.get("bad_data_detail") or {}).items())
               + (f"; unknown messages: {sum(d['unknown_messages'].values())}"
                  if d["unknown_messages"] else ""))
    for t in d["message_types"]:
        fields = " ".join(f["name"] + (f"[{f['unit']}]" if f["unit"] else "")
                          for f in t["fields"])
        inst = t.get("instances") or {}
        extra = f" instances {','.join(inst)}" if len(inst) > 1 else ""
        senders = t.get("senders") or {}
        if len(senders) > 1:
            extra += f" from {','.join(senders)}"
        rate = "   events" if t["rate_hz"] is None else f"{t['rate_hz']:>9.3f} Hz{_dropped(t)}"
        echo(f"  {t['name']:<22} {t['messages']:>7} msgs {rate}{extra}  {fields}")


def info_cmd(
    log: Annotated[Path, typer.Argument(
        help="MCAP, ArduPilot .BIN/.tlog, canonical Parquet or CSV file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
) -> None:
    """Describe a log: MCAP topics, types, counts and rates; ArduPilot message types with
    counts, rates, fields and units, firmware; a table's channels, units, duration, start
    time, gaps and quality."""
    from auvlog.ingest import info

    with naming(log):
        d = info(log)
    if as_json:
        echo_json(d)
    else:
        _print_info(d)


def register(app: typer.Typer) -> None:
    """Add the ingest and info commands."""
    app.command("ingest", cls=Command)(handle_errors(ingest_cmd))
    app.command("info", cls=Command)(handle_errors(info_cmd))
