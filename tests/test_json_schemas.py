"""Every command's ``--json`` output against its schema in docs/json.md: each documented key
present with its documented type; *closed* commands print no other top-level key."""

from __future__ import annotations

import json
import re

import pytest
from conftest import REPO, stderr_lines
from typer.testing import CliRunner

from auvlog.table import read_table, write_table
from auvlog_cli.app import app

runner = CliRunner()
LOGS = REPO / "sample_logs"
VEHICLE = str(REPO / "vehicles" / "auv-r.toml")
EQ53 = str(REPO / "scenarios" / "paper-eq53.toml")
BIN = REPO.parent / "shared" / "data" / "real" / "ardusub-bluerov2-logs" / "small.BIN"
TYPES = {"string": str, "integer": int, "number": (int, float), "boolean": bool,
         "object": dict, "array": list, "null": type(None)}


def _schemas() -> dict[str, tuple[bool, dict[str, str]]]:
    """docs/json.md: heading -> (closed, key -> type)."""
    out: dict[str, tuple[bool, dict[str, str]]] = {}
    for block in re.split(r"^## ", (REPO / "docs" / "json.md").read_text(), flags=re.M)[1:]:
        title, body = block.split("\n", 1)
        rows = dict(re.findall(r"^\| `([^`]+)` \| ([a-z ]+?) \|", body, flags=re.M))
        out[title.strip()] = ("*closed*" in body, rows)
    return out


SCHEMAS = _schemas()


def _values(obj, key: str):
    """The values at a documented key path (``a.b``, ``a[].b``)."""
    values = [obj]
    for part in re.split(r"\.", key):
        many = part.endswith("[]")
        part = part.removesuffix("[]")
        values = [v[part] for v in values]
        if many:
            values = [x for v in values for x in v]
    return values


def check(title: str, out: dict) -> None:
    closed, rows = SCHEMAS[title]
    assert rows, title
    for key, typ in rows.items():
        allowed = tuple(t for name in typ.split(" or ") for t in (
            TYPES[name] if isinstance(TYPES[name], tuple) else (TYPES[name],)))
        try:
            values = _values(out, key)
        except (KeyError, TypeError) as err:
            raise AssertionError(f"{title}: {key} missing ({err})") from None
        for v in values:
            assert isinstance(v, allowed) and not (isinstance(v, bool) and bool not in allowed), (
                title, key, v)
    if closed:
        assert set(out) == {k.split(".")[0].removesuffix("[]") for k in rows}, (title, set(out))


def run_json(*args: str) -> dict:
    res = runner.invoke(app, [*args, "--json"])
    assert res.exit_code == 0, (args, res.output)
    return json.loads(res.stdout)


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    d = tmp_path_factory.mktemp("json")
    out = run_json("ingest", str(LOGS / "field-test-1.csv"), "--map",
                   str(LOGS / "field-test-1.map.toml"), "--out", str(d / "ft1.parquet"))
    frame, meta = read_table(d / "ft1.parquet")
    short = write_table(frame[frame["t"] < 30.0], d / "short.parquet", units=meta["units"],
                        metadata={k: v for k, v in meta.items() if k != "units"})
    return {"dir": d, "ingest": out, "log": d / "ft1.parquet", "short": short}


def test_every_command_has_a_documented_schema():
    commands = {"ingest", "info (Parquet)", "replay", "fit thrust-curve", "fit thruster",
                "simulate", "itae", "compare", "report", "export", "synth", "plot", "dump"}
    assert commands <= {t.removeprefix("auvlog ") for t in SCHEMAS}


def test_ingest(tables):
    check("auvlog ingest", tables["ingest"])
    assert tables["ingest"]["channels"]["M"] == "N*m"


def test_info(tables):
    check("auvlog info (Parquet)", run_json("info", str(tables["log"])))
    check("auvlog info (MCAP)", run_json("info", str(LOGS / "field-test-2.mcap")))
    check("auvlog info (CSV)", run_json("info", str(LOGS / "field-test-1.csv")))
    if BIN.exists():
        check("auvlog info (ArduPilot .BIN / .tlog)", run_json("info", str(BIN)))


def test_replay_and_report(tables):
    d = tables["dir"]
    check("auvlog replay", run_json("replay", str(tables["short"]), "--vehicle", VEHICLE,
                                    "--no-smoother", "--out", str(d / "est.parquet")))
    out = run_json("report", str(tables["short"]), "--no-smoother", "-q", "--out",
                   str(d / "r.html"))
    check("auvlog report", out)
    assert (d / "r.html").exists() and out["sections"][0]["key"] == "summary"


def test_fits(tables):
    check("auvlog fit thrust-curve", run_json("fit", "thrust-curve", str(LOGS / "tank-test.csv")))
    check("auvlog fit thruster", run_json("fit", "thruster", str(tables["short"]), "--vehicle",
                                          VEHICLE, "--thruster", "1", "--param", "K_1"))


def test_simulate_itae_compare(tmp_path):
    run = tmp_path / "run.parquet"
    out = run_json("simulate", EQ53, "--duration", "5", "--out", str(run))
    check("auvlog simulate", out)
    check("auvlog itae", run_json("itae", str(run)))
    assert run_json("itae", str(run))["itae"] == pytest.approx(out["itae"])
    check("auvlog compare", run_json("compare", EQ53, "--duration", "5"))


def test_itae_without_setpoints_is_an_error(tables, tmp_path):
    frame, _ = read_table(tables["short"])
    bare = write_table(frame[["t", "u", "psi"]], tmp_path / "bare.parquet")
    res = runner.invoke(app, ["itae", str(bare), "--json"])
    assert res.exit_code == 2 and res.stdout == ""
    assert "no set-point" in res.stderr and len(stderr_lines(res.stderr)) == 1


def test_export(tables):
    d = tables["dir"]
    out = run_json("export", str(tables["short"]), "--to", "mcap", "--out", str(d / "e.mcap"),
                   "--topic-prefix", "/t2")
    check("auvlog export", out)
    assert out["topics"][0]["topic"] == "/t2/nav" and len(out["layouts"]) == 2
    check("auvlog export", run_json("export", str(tables["short"]), "--to", "csv", "--out",
                                    str(d / "e.csv")))


def test_synth(tmp_path):
    out = run_json("synth", str(tmp_path), "--draws", "1", "--no-tank")
    check("auvlog synth", out)
    assert all((tmp_path / f["path"]).exists() for f in out["files"])
