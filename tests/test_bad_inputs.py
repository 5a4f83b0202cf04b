"""The bad-input catalogue (issue 11): every hostile input a tester tried, run through the CLI.

Each case must exit with code 2 and exactly one stderr line ``error: ...`` naming the file
(where there is one) and the field, print no traceback, leave every file in the working
folder byte-identical (inputs and an already existing output alike) and create nothing (no
output, no temporary file). Classes: ``traceback`` (crashed), ``hang`` (blocked or ran
without end), ``destroyed`` (overwrote an input or a special file), ``partial`` (left
part of an output), ``silent`` (succeeded with a wrong or empty result), ``message`` (a
misleading or extra line), ``security``. Cases other helpers fix are ``xfail(strict=True)``
with the owner in the reason (the lead flips them after merging).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import signal
import stat
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from conftest import REPO, stderr_lines
from mcap.writer import Writer
from typer.testing import CliRunner

from auvlog.schema import CHANNELS
from auvlog.sim import UNITS, simulate
from auvlog.synth import TRUTH_COLUMNS, bollard_sweep
from auvlog.synth_writers import write_multirate_mcap, write_tank_csv, write_vehicle_logger_csv
from auvlog.table import write_table
from auvlog.vehicle import load_vehicle
from auvlog_cli.app import app

runner = CliRunner()
START = "2024-06-01T10:00:00Z"
VEHICLE_TEXT = (REPO / "vehicles" / "auv-r.toml").read_text()
SCENARIO_TEXT = """name = "bad"
duration_s = 5.0
dt_s = 0.01
control_rate_hz = 100.0
vehicle = "vehicle.toml"

[uncertainty]
enabled = true

[setpoints.u_d]
value = 0.5
[setpoints.psi_d]
unit = "deg"
steps = [[0.0, 0.0], [2.0, 30.0]]

[noise]
seed = 1
std = { u = 0.01, psi = 0.003 }
"""


class Hang(BaseException):
    """Raised by the deadline: the command blocked."""


@dataclass(frozen=True)
class Case:
    """One catalogue entry: ``build(ws)`` writes what the case needs and returns the argv."""

    name: str
    kind: str
    build: Callable[[Path], list[str]]
    file: str | None  # a name the error line must contain (None: an option, no file)
    field: str  # text naming the field or option
    xfail: str | None = None  # owner and reason, for a case another helper fixes
    seconds: float = 30.0  # longer counts as a hang


# ----------------------------------------------------------------------------- inputs
@pytest.fixture(scope="module")
def ws(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder of good inputs: canonical log and truth, CSV/MCAP logs with mappings, tank
    test, vehicle, scenario, an existing output and a FIFO."""
    d = tmp_path_factory.mktemp("bad-inputs")
    (d / "vehicle.toml").write_text(VEHICLE_TEXT)
    (d / "scenario.toml").write_text(SCENARIO_TEXT)
    from auvlog.sim.scenario import scenario_from_dict

    sc = scenario_from_dict({"name": "ws", "duration_s": 40.0, "setpoints": {
        "u_d": {"value": 0.6}, "psi_d": {"steps": [[0.0, 0.0], [20.0, 0.5]]},
        "z_d": {"value": 1.0}}})
    run = simulate(sc, "smc-dob", noise=True, seed=3).frame
    frame = run.iloc[::10].reset_index(drop=True)
    canon = [c for c in frame.columns if c in CHANNELS]
    write_table(frame[canon], d / "log.parquet", units={c: UNITS[c] for c in canon},
                metadata={"start_time_utc": START})
    write_table(frame[list(TRUTH_COLUMNS)], d / "truth.parquet",
                units={c: UNITS[c] for c in TRUTH_COLUMNS})
    shutil.copy(d / "log.parquet", d / "existing.parquet")
    write_vehicle_logger_csv(frame, d / "log.csv", d / "log.map.toml", START)
    write_multirate_mcap(run.iloc[::5].reset_index(drop=True), d / "log.mcap", START,
                         d / "mcap.map.toml")
    write_tank_csv(bollard_sweep(load_vehicle()), d / "tank.csv", d / "tank.map.toml")
    os.mkfifo(d / "fifo")
    return d


def _write(ws: Path, name: str, text: str) -> str:
    (ws / name).write_text(text)
    return str(ws / name)


def _meta(ws: Path, name: str, raw: bytes) -> str:
    """The canonical log with its ``auvlog`` metadata replaced by ``raw``."""
    table = pq.read_table(ws / "log.parquet")
    md = {**(table.schema.metadata or {}), b"auvlog": raw}
    pq.write_table(table.replace_schema_metadata(md), ws / name)
    return str(ws / name)


def _frame(ws: Path, name: str, frame: pd.DataFrame) -> str:
    """``frame`` as a Parquet file without auvlog metadata."""
    frame.to_parquet(ws / name, index=False)
    return str(ws / name)


def _log(ws: Path) -> pd.DataFrame:
    return pd.read_parquet(ws / "log.parquet")


def _scenario(ws: Path, name: str, old: str, new: str) -> str:
    assert old in SCENARIO_TEXT, old
    return _write(ws, name, SCENARIO_TEXT.replace(old, new, 1))


def _vehicle(ws: Path, name: str, old: str, new: str) -> str:
    assert old in VEHICLE_TEXT, old
    return _write(ws, name, VEHICLE_TEXT.replace(old, new, 1))


def _mcap(ws: Path, name: str, *, topic: str = "/nav", log_time: int = 10**18,
          payload: bytes = b'{"u": 1.0, "psi": 0.1}', n: int = 3) -> str:
    with (ws / name).open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel(topic, "json", sid)
        for k in range(n):
            w.add_message(cid, log_time=log_time + k, publish_time=log_time + k, data=payload)
        w.finish()
    return str(ws / name)


def _fifo(ws: Path) -> str:
    return str(ws / "fifo")


DEEP = "x = " + "[" * 3000 + "]" * 3000 + "\n"


def _v(ws: Path) -> str:
    return str(ws / "vehicle.toml")


def _replay(ws: Path, log: str, *extra: str) -> list[str]:
    return ["replay", log, "--vehicle", _v(ws), "--out", str(ws / "existing.parquet"),
            "--no-smoother", *extra]


def _ingest_csv(ws: Path, csv: str, mapping: str | None, *extra: str) -> list[str]:
    return ["ingest", csv, *(["--map", mapping] if mapping else []), "--out",
            str(ws / "existing.parquet"), *extra]


TIME_MAP = '[time]\ncolumn = "stamp"\nformat = "{fmt}"\n[channels.u]\ncolumn = "u"\n'


# ----------------------------------------------------------------------------- cases
def _cases() -> list[Case]:
    c: list[Case] = []

    def add(name: str, kind: str, file: str | None, field: str,
            build: Callable[[Path], list[str]], xfail: str | None = None,
            seconds: float = 30.0) -> None:
        c.append(Case(name, kind, build, file, field, xfail, seconds))

    # --- Parquet inputs whose metadata is not JSON or has the wrong types
    for cmd in ("info", "replay", "export", "report"):
        def argv(ws: Path, p: str, cmd: str = cmd) -> list[str]:
            return {"info": ["info", p],
                    "replay": _replay(ws, p),
                    "export": ["export", p, "--to", "csv", "--out", str(ws / "existing.parquet")],
                    "report": ["report", p, "--out", str(ws / "r.html"), "-q", "--no-smoother"],
                    }[cmd]

        add(f"{cmd}: metadata not JSON", "traceback", f"{cmd}-m1.parquet", "metadata",
            lambda ws, a=argv, n=f"{cmd}-m1.parquet": a(ws, _meta(ws, n, b"{units: oops")))
        add(f"{cmd}: metadata a JSON array", "traceback", f"{cmd}-m2.parquet", "metadata",
            lambda ws, a=argv, n=f"{cmd}-m2.parquet": a(ws, _meta(ws, n, b"[1, 2]")))
        add(f"{cmd}: units a number", "traceback", f"{cmd}-m3.parquet", "metadata.units",
            lambda ws, a=argv, n=f"{cmd}-m3.parquet": a(ws, _meta(ws, n, b'{"units": 5}')))
        add(f"{cmd}: quality a string", "traceback", f"{cmd}-m4.parquet", "metadata.quality",
            lambda ws, a=argv, n=f"{cmd}-m4.parquet": a(ws, _meta(ws, n, b'{"quality": "x"}')))
    add("info: a unit a number", "traceback", "m5.parquet", "metadata.units.u",
        lambda ws: ["info", _meta(ws, "m5.parquet", b'{"units": {"u": 5}}')])
    add("info: gap end text", "traceback", "m6.parquet", "metadata.quality.gaps[0][1]",
        lambda ws: ["info", _meta(ws, "m6.parquet", b'{"quality": {"gaps": [[0, "a"]]}}')])
    add("report: problems numbers", "traceback", "m7.parquet", "metadata.quality.problems[0]",
        lambda ws: ["report", _meta(ws, "m7.parquet", b'{"quality": {"problems": [1]}}'),
                    "--out", str(ws / "r.html"), "-q"])
    add("report: empty_cells text", "traceback", "m8.parquet", "metadata.quality.empty_cells.u",
        lambda ws: ["report", _meta(ws, "m8.parquet",
                                    b'{"quality": {"empty_cells": {"u": "many"}}}'),
                    "--out", str(ws / "r.html"), "-q"])
    add("replay: start time a number", "traceback", "m9.parquet", "metadata.start_time_utc",
        lambda ws: _replay(ws, _meta(ws, "m9.parquet", b'{"start_time_utc": 5}')))
    add("export mcap: start time not a time", "traceback", "m10.parquet",
        "metadata.start_time_utc",
        lambda ws: ["export", _meta(ws, "m10.parquet", b'{"start_time_utc": "9999-99-99"}'),
                    "--to", "mcap", "--out", str(ws / "e.mcap")])
    add("info: rate_hz negative", "traceback", "m11.parquet", "metadata.rate_hz",
        lambda ws: ["info", _meta(ws, "m11.parquet", b'{"rate_hz": -1}')])
    add("info: metadata nested 100000 deep", "traceback", "m12.parquet", "metadata",
        lambda ws: ["info", _meta(ws, "m12.parquet", b"[" * 100_000 + b"]" * 100_000)])
    add("info: a text column", "traceback", "text.parquet", "u",
        lambda ws: ["info", _frame(ws, "text.parquet", _log(ws).assign(u="fast"))])
    add("replay: truth whose t is text", "traceback", "tt.parquet", "t",
        lambda ws: _replay(ws, str(ws / "log.parquet"), "--truth", _frame(
            ws, "tt.parquet", pd.DataFrame({"t": ["a", "b"], "loss_true_1": [1.0, 2.0]}))))
    add("replay: truth without t", "message", "tnot.parquet", "t",
        lambda ws: _replay(ws, str(ws / "log.parquet"), "--truth", _frame(
            ws, "tnot.parquet", pd.DataFrame({"time": [0.0, 1.0], "loss_true_1": [1.0, 2.0]}))))
    # --- numbers given on the command line
    for value in ("0", "nan", "-1"):
        add(f"replay --max-gap {value}", "traceback", None, "--max-gap",
            lambda ws, v=value: _replay(ws, str(ws / "log.parquet"), "--max-gap", v))
    add("replay: a 1-row log", "traceback", "one.parquet", "t",
        lambda ws: _replay(ws, _frame(ws, "one.parquet", _log(ws).iloc[:1])))
    add("export mcap: a NaN time", "traceback", "nant.parquet", "t",
        lambda ws: ["export", _frame(ws, "nant.parquet", _log(ws).assign(
            t=lambda f: f.t.where(f.index != 5))), "--to", "mcap", "--out", str(ws / "e.mcap")])
    add("export mcap: t = 1e300", "traceback", "huget.parquet", "t",
        lambda ws: ["export", _frame(ws, "huget.parquet", pd.DataFrame(
            {"t": [0.0, 1e300], "u": [0.0, 0.0]})), "--to", "mcap", "--out",
            str(ws / "e.mcap")])
    add("simulate --duration inf", "traceback", None, "--duration",
        lambda ws: ["simulate", str(ws / "scenario.toml"), "--duration", "inf", "--out",
                    str(ws / "existing.parquet")])
    add("simulate --duration -5", "traceback", None, "--duration",
        lambda ws: ["simulate", str(ws / "scenario.toml"), "--duration", "-5", "--out",
                    str(ws / "existing.parquet")])
    add("simulate --duration 1e9 (hundreds of GiB)", "traceback", "scenario.toml", "duration_s",
        lambda ws: ["simulate", str(ws / "scenario.toml"), "--duration", "1e9", "--out",
                    str(ws / "existing.parquet")])
    add("simulate --seed -1", "traceback", None, "--seed",
        lambda ws: ["simulate", str(ws / "scenario.toml"), "--noise", "--seed", "-1",
                    "--out", str(ws / "existing.parquet")])
    add("compare --duration nan", "traceback", None, "--duration",
        lambda ws: ["compare", str(ws / "scenario.toml"), "--duration", "nan"])
    add("simulate --controller pid", "message", None, "--controller",
        lambda ws: ["simulate", str(ws / "scenario.toml"), "--controller", "pid", "--out",
                    str(ws / "existing.parquet")])
    add("synth --seed -1", "traceback", None, "--seed",
        lambda ws: ["synth", str(ws / "synth-out"), "--seed", "-1"])
    add("synth --rate 0", "traceback", None, "--rate",
        lambda ws: ["synth", str(ws / "synth-out"), "--rate", "0"])
    # --- scenario files
    for name, old, new, field in [
        ("initial = 5", "[uncertainty]", "initial = 5\n[uncertainty]", "initial"),
        ("initial.u text", "[uncertainty]", 'initial = { u = "fast" }\n[uncertainty]',
         "initial.u"),
        ("noise = {std = 5}", "std = { u = 0.01, psi = 0.003 }", "std = 5", "noise.std"),
        ("noise.std.u < 0", "std = { u = 0.01", "std = { u = -0.01", "noise.std.u"),
        ("seed = \"abc\"", "seed = 1", 'seed = "abc"', "noise.seed"),
        ("seed = -3", "seed = 1", "seed = -3", "noise.seed"),
        ("seed = 1.5", "seed = 1", "seed = 1.5", "noise.seed"),
        ("vehicle = 5", 'vehicle = "vehicle.toml"', "vehicle = 5", "vehicle"),
        ("uncertainty = 5", "[uncertainty]\nenabled = true", "uncertainty = 5", "uncertainty"),
        ("gamma_rad wrong length", "enabled = true", "enabled = true\ngamma_rad = [0.1]",
         "uncertainty.gamma_rad"),
        ("setpoints.u_d = 5", "[setpoints.u_d]\nvalue = 0.5", "", "setpoints.u_d"),
        ("steps = 5", "steps = [[0.0, 0.0], [2.0, 30.0]]", "steps = 5", "setpoints.psi_d.steps"),
        ("unit = 5", 'unit = "deg"', "unit = 5", "setpoints.psi_d.unit"),
        ("sine amplitude text", "[setpoints.u_d]\nvalue = 0.5",
         '[setpoints.u_d]\nsine = { amplitude = "big" }', "setpoints.u_d.sine.amplitude"),
        ("sine offset (unknown)", "[setpoints.u_d]\nvalue = 0.5",
         "[setpoints.u_d]\nsine = { offset = 1.0 }", "setpoints.u_d.sine.offset"),
        ("name = 5", 'name = "bad"', "name = 5", "name"),
        ("duration_s = 1e9", "duration_s = 5.0", "duration_s = 1e9", "duration_s"),
        ("dt_s = 1e-9", "dt_s = 0.01\ncontrol_rate_hz = 100.0",
         "dt_s = 1e-9\ncontrol_rate_hz = 100.0", "duration_s"),
        ("duration_s = inf", "duration_s = 5.0", "duration_s = inf", "duration_s"),
    ]:
        if name == "setpoints.u_d = 5":
            new = "[setpoints]\nu_d = 5"
            old = "[setpoints.u_d]\nvalue = 0.5"
        fname = f"sc-{len(c)}.toml"
        add(f"scenario {name}", "traceback", fname, field,
            lambda ws, o=old, n=new, f=fname: [
                "simulate", _scenario(ws, f, o, n), "--out", str(ws / "existing.parquet")])
    for name, old, new, field in [
        ("enabled = \"false\" (read as true)", "enabled = true", 'enabled = "false"',
         "uncertainty.enabled"),
        ("saturation = \"yes\"", "[uncertainty]", 'saturation = "yes"\n[uncertainty]',
         "saturation"),
        ("feedforward = 1", "[uncertainty]", "feedforward = 1\n[uncertainty]", "feedforward"),
    ]:
        fname = f"sc-{len(c)}.toml"
        add(f"scenario {name}", "silent", fname, field,
            lambda ws, o=old, n=new, f=fname: [
                "simulate", _scenario(ws, f, o, n), "--out", str(ws / "existing.parquet")])
    add("scenario nested 3000 deep", "traceback", "deep-sc.toml", "nested too deeply",
        lambda ws: ["simulate", _write(ws, "deep-sc.toml", DEEP), "--out",
                    str(ws / "existing.parquet")])
    # --- vehicle files
    for name, old, new, field in [
        ("provenance = 5", 'name = "AUV-R', 'provenance = 5\nname = "AUV-R', "provenance"),
        ("name = 5", 'name = "AUV-R"', "name = 5", "name"),
        ("mass a list", "mass_kg = 44.1", "mass_kg = [44.1]", "rigid_body.mass_kg"),
        ("C_n inf", "C_n = [0.87, 0.87, 0.87, 0.87]", "C_n = [0.87, inf, 0.87, 0.87]",
         "thrusters.C_n[1]"),
    ]:
        fname = f"v-{len(c)}.toml"
        add(f"vehicle {name}", "traceback", fname, field,
            lambda ws, o=old, n=new, f=fname: [
                "simulate", str(ws / "scenario.toml"), "--vehicle", _vehicle(ws, f, o, n),
                "--out", str(ws / "existing.parquet")])
    add("vehicle nested 3000 deep", "traceback", "deep-v.toml", "nested too deeply",
        lambda ws: ["replay", str(ws / "log.parquet"), "--vehicle",
                    _write(ws, "deep-v.toml", DEEP), "--out", str(ws / "existing.parquet")])
    # --- mappings
    for enc in ("undefined", "rot13"):
        add(f"mapping encoding = {enc}", "traceback", f"enc-{enc}.map.toml", "csv.encoding",
            lambda ws, e=enc: _ingest_csv(ws, str(ws / "log.csv"), _write(
                ws, f"enc-{e}.map.toml", f'[csv]\nencoding = "{e}"\n'
                + (ws / "log.map.toml").read_text())))
    add("mapping nested 3000 deep", "traceback", "deep.map.toml", "nested too deeply",
        lambda ws: _ingest_csv(ws, str(ws / "log.csv"), _write(ws, "deep.map.toml", DEEP)))
    add("mapping maps no channel", "silent", "none.map.toml", "channels",
        lambda ws: _ingest_csv(ws, str(ws / "log.csv"), _write(
            ws, "none.map.toml", '[time]\ncolumn = "stamp_ms"\nformat = "epoch_ms"\n')))
    # --- MCAP times
    add("ingest: MCAP log_time 2^63", "traceback", "t63.mcap", "/nav",
        lambda ws: ["ingest", _mcap(ws, "t63.mcap", log_time=2**63), "--out",
                    str(ws / "existing.parquet")])
    add("info: MCAP log_time 2^64 - 4", "traceback", "t64.mcap", "2^63",
        lambda ws: ["info", _mcap(ws, "t64.mcap", log_time=2**64 - 4)])
    # --- CSV times out of range (were "time goes backwards" or silently wrapped)
    for name, fmt, value in [("epoch_ms beyond int64", "epoch_ms", "99999999999999999999"),
                             ("epoch_s 1e308", "epoch_s", "1e308"),
                             ("seconds 1e308", "seconds", "1e308"),
                             ("seconds inf", "seconds", "inf")]:
        stem = f"tm-{len(c)}"
        add(f"ingest: CSV {name}", "message", f"{stem}.csv", "time.column",
            lambda ws, f=fmt, v=value, n=stem: _ingest_csv(
                ws, _write(ws, f"{n}.csv", f"stamp,u\n1,1\n{v},2\n3,3\n"),
                _write(ws, f"{n}.map.toml", TIME_MAP.format(fmt=f))))
    # --- logs that are not logs
    add("info README.md", "silent", "README.md", "not a CSV log",
        lambda ws: ["info", str(shutil.copy(REPO / "README.md", ws / "README.md"))])
    add("ingest README.md", "silent", "README-copy.md", "no `t` column",
        lambda ws: _ingest_csv(ws, str(shutil.copy(REPO / "README.md", ws / "README-copy.md")),
                               None))
    add("ingest: a CSV without channels", "silent", "tonly.csv", "header",
        lambda ws: _ingest_csv(ws, _write(ws, "tonly.csv", "t,foo,bar\n0,1,2\n1,2,3\n"), None))
    add("ingest: a CSV line short of fields mid-file", "message", "mid.csv",
        "line 3: expected 2 fields, got 1",
        lambda ws: _ingest_csv(ws, _write(ws, "mid.csv", "t,u\n0,1\n1\n2,3\n"), None))
    add("ingest --strict: a CSV whose last line is cut", "silent", "cut.csv", "quality",
        lambda ws: _ingest_csv(ws, _write(ws, "cut.csv", "t,u\n0,1\n1,2\n2"), None,
                               "--strict"))
    add("ingest --strict: a CSV column Psi[deg] (near psi)", "silent", "near.csv", "quality",
        lambda ws: _ingest_csv(ws, _write(ws, "near.csv", "t,u,Psi[deg]\n0,1,5\n1,1,6\n"),
                               None, "--strict"))
    add("ingest: a canonical CSV's time_utc off its t", "silent", "utc.csv", "time_utc",
        lambda ws: _ingest_csv(ws, _write(ws, "utc.csv", "t[s],time_utc,u[m/s]\n"
                                          "0,2024-06-01T10:00:00Z,1\n1,2024-06-01T10:00:05Z,1\n"),
                               None))
    add("info: a CSV header without rows", "silent", "hdr.csv", "no data rows",
        lambda ws: ["info", _write(ws, "hdr.csv", "t,u\n")])
    add("itae: a table without set-points", "silent", "nosp.parquet", "u_d",
        lambda ws: ["itae", _frame(ws, "nosp.parquet", _log(ws)[["t", "u", "psi", "z"]])])
    add("itae: a 1-row table", "silent", "one-itae.parquet", "t",
        lambda ws: ["itae", _frame(ws, "one-itae.parquet", _log(ws).iloc[:1])])
    # --- values that are not numbers, decompression bombs, NaN everywhere
    add("ingest --strict: a CSV value 1e999 (inf)", "silent", "inf.csv", "quality",
        lambda ws: _ingest_csv(ws, _write(ws, "inf.csv", "t,u\n0,1\n1,1e999\n2,1\n"), None,
                               "--strict"))
    add("ingest --strict: an MCAP JSON value 1e999", "silent", "inf.mcap", "quality",
        lambda ws: ["ingest", _mcap(ws, "inf.mcap", payload=b'{"u": 1e999, "psi": 0.1}'),
                    "--out", str(ws / "existing.parquet"), "--strict"])
    add("ingest: an MCAP chunk inflating 2 kB to 64 MiB", "hang", "bomb.mcap", "",
        lambda ws: ["ingest", _bomb(ws), "--out", str(ws / "existing.parquet")])
    add("itae: every tracked error NaN scores 0", "silent", "nan-itae.parquet", "u",
        lambda ws: ["itae", _frame(ws, "nan-itae.parquet", _log(ws).assign(
            u=np.nan, psi=np.nan, z=np.nan, theta=np.nan))])
    add("synth onto an existing file", "traceback", "afile", "OUT_DIR",
        lambda ws: ["synth", _write(ws, "afile", "x")])
    # --- errors that named no file
    add("replay: log missing the forces names the log", "message", "noforce.parquet", "X",
        lambda ws: _replay(ws, _frame(ws, "noforce.parquet",
                                      _log(ws).drop(columns=["X", "Z", "M", "N"])), "--only",
                           "td"))
    add("replay --only gain: log without n_i names the log", "message", "non.parquet", "n",
        lambda ws: _replay(ws, _frame(ws, "non.parquet", _log(ws).drop(
            columns=[f"n_{i}" for i in range(1, 5)])), "--only", "gain"))
    add("fit thruster: log without n_i names the log", "message", "nofit.parquet", "thrusters",
        lambda ws: ["fit", "thruster", _frame(ws, "nofit.parquet", _log(ws)[["t", "u"]]),
                    "--vehicle", _v(ws)])
    add("replay --write-vehicle without a fit", "message", "log.parquet", "--write-vehicle",
        lambda ws: _replay(ws, str(ws / "log.parquet"), "--only", "gain", "--write-vehicle",
                           str(ws / "new-vehicle.toml")))
    # --- non-regular inputs (a FIFO blocks a reader forever)
    for name, build in [
        ("info", lambda ws: ["info", _fifo(ws)]),
        ("ingest log", lambda ws: ["ingest", _fifo(ws), "--out", str(ws / "existing.parquet")]),
        ("ingest --map", lambda ws: _ingest_csv(ws, str(ws / "log.csv"), _fifo(ws))),
        ("ingest --vehicle", lambda ws: _ingest_csv(ws, str(ws / "log.csv"),
                                                    str(ws / "log.map.toml"), "--vehicle",
                                                    _fifo(ws))),
        ("replay log", lambda ws: _replay(ws, _fifo(ws))),
        ("replay --vehicle", lambda ws: ["replay", str(ws / "log.parquet"), "--vehicle",
                                         _fifo(ws), "--out", str(ws / "existing.parquet")]),
        ("replay --truth", lambda ws: _replay(ws, str(ws / "log.parquet"), "--truth",
                                              _fifo(ws))),
        ("simulate scenario", lambda ws: ["simulate", _fifo(ws), "--out",
                                          str(ws / "existing.parquet")]),
        ("report log", lambda ws: ["report", _fifo(ws), "--out", str(ws / "r.html"), "-q"]),
        ("fit thrust-curve tank", lambda ws: ["fit", "thrust-curve", _fifo(ws)]),
        ("export", lambda ws: ["export", _fifo(ws), "--to", "csv", "--out",
                               str(ws / "existing.parquet")]),
        ("itae", lambda ws: ["itae", _fifo(ws)]),
    ]:
        add(f"FIFO as {name}", "hang", "fifo", "FIFO", build)
    add("a device as the log", "hang", "/dev/zero", "device", lambda ws: ["info", "/dev/zero"])
    add("replay: huge steps and --max-gap 1e12", "hang", "steps.parquet", "max_gap_s",
        lambda ws: _replay(ws, _frame(ws, "steps.parquet", _log(ws).iloc[:3].assign(
            t=[0.0, 1e9, 2e9])), "--max-gap", "1e12", "--only", "td"))
    add("replay: huge steps, --max-gap inf, smoother", "hang", "steps2.parquet", "max_gap_s",
        lambda ws: ["replay", _frame(ws, "steps2.parquet", _log(ws).iloc[:3].assign(
            t=[0.0, 2e5, 4e5])), "--vehicle", _v(ws), "--out", str(ws / "existing.parquet"),
            "--max-gap", "inf", "--only", "gain", "--smoother"])
    # --- outputs that would destroy an input or a special file
    out_cases = [
        ("export --out = the log", "log.parquet", "--out",
         lambda ws: ["export", str(ws / "log.parquet"), "--to", "csv", "--out",
                     str(ws / "log.parquet")]),
        ("ingest --out = the log", "log.csv", "--out",
         lambda ws: ["ingest", str(ws / "log.csv"), "--map", str(ws / "log.map.toml"),
                     "--out", str(ws / "log.csv")]),
        ("ingest --out = the mapping", "log.map.toml", "--out",
         lambda ws: ["ingest", str(ws / "log.csv"), "--map", str(ws / "log.map.toml"),
                     "--out", str(ws / "log.map.toml")]),
        ("ingest --out = the vehicle", "vehicle.toml", "--out",
         lambda ws: ["ingest", str(ws / "log.csv"), "--map", str(ws / "log.map.toml"),
                     "--vehicle", _v(ws), "--out", _v(ws)]),
        ("replay --out = the log", "log.parquet", "--out",
         lambda ws: ["replay", str(ws / "log.parquet"), "--vehicle", _v(ws), "--out",
                     str(ws / "log.parquet")]),
        ("replay --out = the vehicle", "vehicle.toml", "--out",
         lambda ws: ["replay", str(ws / "log.parquet"), "--vehicle", _v(ws), "--out", _v(ws)]),
        ("replay --out = the truth", "truth.parquet", "--out",
         lambda ws: ["replay", str(ws / "log.parquet"), "--vehicle", _v(ws), "--truth",
                    str(ws / "truth.parquet"), "--out", str(ws / "truth.parquet")]),
        ("replay --write-vehicle = the vehicle", "vehicle.toml", "--write-vehicle",
         lambda ws: _replay(ws, str(ws / "log.parquet"), "--write-vehicle", _v(ws))),
        ("replay --write-vehicle = --out", "existing.parquet", "--write-vehicle",
         lambda ws: _replay(ws, str(ws / "log.parquet"), "--write-vehicle",
                            str(ws / "existing.parquet"))),
        ("report --out = the log", "log.csv", "--out",
         lambda ws: ["report", str(ws / "log.csv"), "--map", str(ws / "log.map.toml"),
                     "--out", str(ws / "log.csv")]),
        ("report --out = the tank file", "tank.csv", "--out",
         lambda ws: ["report", str(ws / "log.parquet"), "--tank", str(ws / "tank.csv"),
                     "--out", str(ws / "tank.csv")]),
        ("simulate --out = the scenario", "scenario.toml", "--out",
         lambda ws: ["simulate", str(ws / "scenario.toml"), "--out", str(ws / "scenario.toml")]),
        ("simulate --out = the scenario's vehicle", "vehicle.toml", "--out",
         lambda ws: ["simulate", str(ws / "scenario.toml"), "--out", _v(ws)]),
        ("fit thrust-curve --write-vehicle = --vehicle", "vehicle.toml", "--write-vehicle",
         lambda ws: ["fit", "thrust-curve", str(ws / "tank.csv"), "--vehicle", _v(ws),
                     "--write-vehicle", _v(ws)]),
        ("fit thrust-curve --plot = the tank file", "tank.csv", "--plot",
         lambda ws: ["fit", "thrust-curve", str(ws / "tank.csv"), "--plot",
                     str(ws / "tank.csv")]),
        ("fit thruster --write-vehicle = --vehicle", "vehicle.toml", "--write-vehicle",
         lambda ws: ["fit", "thruster", str(ws / "log.parquet"), "--vehicle", _v(ws),
                     "--write-vehicle", _v(ws)]),
        ("--out a hard link to the log", "hard.parquet", "--out",
         lambda ws: ["export", str(ws / "log.parquet"), "--to", "csv", "--out",
                     _hardlink(ws)]),
        ("--out sub/../log.parquet", "log.parquet", "--out",
         lambda ws: ["export", str(ws / "log.parquet"), "--to", "csv", "--out",
                     str(ws / "sub" / ".." / "log.parquet")]),
        ("--out a FIFO", "fifo", "--out",
         lambda ws: ["export", str(ws / "log.parquet"), "--to", "csv", "--out", _fifo(ws)]),
        ("--out a symbolic link", "link.csv", "--out",
         lambda ws: ["export", str(ws / "log.parquet"), "--to", "csv", "--out",
                     _symlink(ws, "link.csv", "target.csv")]),
        ("--out a symbolic link to the log", "link-log.parquet", "--out",
         lambda ws: ["export", str(ws / "log.parquet"), "--to", "csv", "--out",
                     _symlink(ws, "link-log.parquet", "log.parquet")]),
        ("--out a folder", "afolder", "--out",
         lambda ws: ["export", str(ws / "log.parquet"), "--to", "csv", "--out", _folder(ws)]),
        ("--out inside a regular file", "log.csv", "--out",
         lambda ws: ["export", str(ws / "log.parquet"), "--to", "csv", "--out",
                     str(ws / "log.csv" / "x.csv")]),
    ]
    if os.geteuid() == 0:  # as root os.replace would turn the device into a file
        out_cases.append(("--out a device node", "null-dev", "--out",
                          lambda ws: ["export", str(ws / "log.parquet"), "--to", "csv", "--out",
                                      _device(ws)]))
    for name, file, field, build in out_cases:
        add(name, "destroyed", file, field, build)
    # --- security: a scenario's vehicle is confined, terminal output is sanitised
    add("scenario vehicle an absolute path", "security", "abs.toml", "vehicle",
        lambda ws: ["simulate", _scenario(ws, "abs.toml", 'vehicle = "vehicle.toml"',
                                          f'vehicle = "{ws / "vehicle.toml"}"'), "--out",
                    str(ws / "existing.parquet")])
    add("scenario vehicle outside its folder", "security", "up.toml", "vehicle",
        lambda ws: ["simulate", _scenario(ws, "up.toml", 'vehicle = "vehicle.toml"',
                                          'vehicle = "../../etc/shadow"'), "--out",
                    str(ws / "existing.parquet")])
    add("scenario vehicle a link out of its folder", "security", "sub/linked.toml", "vehicle",
        lambda ws: ["simulate", _linked_scenario(ws), "--out", str(ws / "existing.parquet")])
    add("escape sequence in a mapping key", "security", "esc.map.toml", "\\x1b[2J",
        lambda ws: _ingest_csv(ws, str(ws / "log.csv"), _write(
            ws, "esc.map.toml", '[channels."\\u001b[2Ju"]\ncolumn = "u"\n')))
    add("newline in a mapping key", "security", "nl.map.toml", "a\\nb",
        lambda ws: _ingest_csv(ws, str(ws / "log.csv"), _write(
            ws, "nl.map.toml", '[channels."a\\nb"]\ncolumn = "u"\n')))
    add("escape sequence in a file name", "security", "\\x1b]0;pwned\\x07.csv", "file not found",
        lambda ws: ["info", str(ws / "\x1b]0;pwned\x07.csv")])
    return c


def _bomb(ws: Path, size: int = 64 << 20) -> str:
    """An MCAP whose one zstd chunk inflates ~2 kB of data to ``size`` bytes of zeros."""
    import io
    import struct

    import zstandard
    from mcap.writer import CompressionType

    zobj = zstandard.ZstdCompressor().compressobj(size=size)
    comp = b"".join(zobj.compress(bytes(1 << 20)) for _ in range(size >> 20)) + zobj.flush()
    buf = io.BytesIO()
    w = Writer(buf, compression=CompressionType.ZSTD)
    w.start()
    cid = w.register_channel("/nav", "json", w.register_schema("s", "jsonschema", b"{}"))
    w.add_message(cid, log_time=1, publish_time=1, data=b'{"u": 1.0}')
    w.finish()
    raw = buf.getvalue()
    i = raw.index(b"\x06", 8)  # the chunk record: opcode, length, then its fields
    start, end, _, _ = struct.unpack_from("<QQQI", raw, i + 9)
    name_len = struct.unpack_from("<I", raw, i + 37)[0]
    at = i + 41 + name_len
    old_len = struct.unpack_from("<Q", raw, at)[0]
    body = (struct.pack("<QQQI", start, end, size, 0) + raw[i + 37:at]
            + struct.pack("<Q", len(comp)) + comp)
    chunk = b"\x06" + struct.pack("<Q", len(body)) + body
    (ws / "bomb.mcap").write_bytes(raw[:i] + chunk + raw[at + 8 + old_len:])
    return str(ws / "bomb.mcap")


def _hardlink(ws: Path) -> str:
    p = ws / "hard.parquet"
    if not p.exists():
        os.link(ws / "log.parquet", p)
    return str(p)


def _symlink(ws: Path, name: str, target: str) -> str:
    p = ws / name
    if not p.is_symlink():
        p.symlink_to(target)
    return str(p)


def _folder(ws: Path) -> str:
    (ws / "afolder").mkdir(exist_ok=True)
    return str(ws / "afolder")


def _device(ws: Path) -> str:
    p = ws / "null-dev"
    if not p.exists():
        os.mknod(p, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    return str(p)


def _linked_scenario(ws: Path) -> str:
    sub = ws / "sub"
    sub.mkdir(exist_ok=True)
    outside = ws.parent / f"{ws.name}-outside.toml"
    outside.write_text(VEHICLE_TEXT)
    link = sub / "vehicle.toml"
    if not link.is_symlink():
        link.symlink_to(outside)
    (sub / "linked.toml").write_text(SCENARIO_TEXT)
    return str(sub / "linked.toml")


CASES = _cases()


def _snapshot(ws: Path) -> dict[str, str]:
    """Every entry under ``ws`` (and the bundled vehicle): SHA-256 of regular files, the
    kind of anything else (a FIFO is never opened)."""
    out = {}
    for p in [*sorted(ws.rglob("*")), REPO / "vehicles" / "auv-r.toml"]:
        st = os.lstat(p)
        if stat.S_ISREG(st.st_mode):
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[str(p)] = f"mode {stat.S_IFMT(st.st_mode):o}"
    return out


@contextlib.contextmanager
def deadline(seconds: float) -> Iterator[None]:
    """Raise :class:`Hang` if the block runs longer than ``seconds`` (a FIFO read, a bomb)
    instead of hanging the suite."""
    def on_alarm(_signum: int, _frame: object) -> None:
        raise Hang(f"the command ran for more than {seconds:g} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def check_one_line_error(res, file: str | None, field: str) -> str:
    """Exit 2, one ``error:`` line on stderr naming ``file`` and ``field``, no traceback."""
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert res.exit_code == 2, (res.exit_code, res.stdout[-500:], res.stderr[-500:])
    lines = stderr_lines(res.stderr)
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith("error: "), line
    assert "Traceback" not in res.output
    if file is not None:
        assert file in line, (file, line)
    assert field in line, (field, line)
    assert ".tmp" not in line, line
    assert not re.search("[\x00-\x08\x0b-\x1f\x7f]", line), line
    return line


@pytest.mark.parametrize("case", [
    pytest.param(k, id=f"{k.kind}: {k.name}", marks=[pytest.mark.xfail(strict=True, reason=k.xfail)]
                 if k.xfail else []) for k in CASES])
def test_bad_input(case: Case, ws: Path) -> None:
    argv = case.build(ws)
    before = _snapshot(ws)
    with deadline(case.seconds):
        res = runner.invoke(app, argv)
    check_one_line_error(res, case.file, case.field)
    after = _snapshot(ws)
    assert after == before, {k: (before.get(k), after.get(k)) for k in set(before) | set(after)
                             if before.get(k) != after.get(k)}


def test_catalogue_covers_every_class() -> None:
    kinds = {}
    for k in CASES:
        kinds[k.kind] = kinds.get(k.kind, 0) + 1
    assert set(kinds) == {"traceback", "hang", "destroyed", "silent", "message", "security"}
    assert len(CASES) >= 80, kinds
    assert len({k.name for k in CASES}) == len(CASES)
