"""The simulate / itae / compare commands and the CLI's error contract."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import SCENARIOS
from typer.testing import CliRunner

from auvlog.table import read_table
from auvlog_cli.app import app

runner = CliRunner()
EQ53 = str(SCENARIOS / "paper-eq53.toml")


def test_compare_json_has_the_documented_shape():
    res = runner.invoke(app, ["compare", EQ53, "--json", "--duration", "60"])
    assert res.exit_code == 0, res.output
    obj = json.loads(res.stdout)
    assert obj["duration_s"] == 60.0 and obj["units"] == "si"
    assert set(obj["itae"]) == {"smc_nominal", "smc", "ssc", "smc_dob"}
    for row in obj["itae"].values():
        assert set(row) == {"u", "psi", "theta", "z"}
        assert all(v > 0 for v in row.values())


def test_simulate_then_itae(tmp_path):
    out = tmp_path / "run.parquet"
    res = runner.invoke(app, ["simulate", EQ53, "--controller", "ssc", "--duration", "20",
                              "--out", str(out)])
    assert res.exit_code == 0, res.output
    frame, meta = read_table(out)
    assert len(frame) == 2001
    assert meta["units"]["psi"] == "rad" and meta["units"]["loss_true_1"] == "N"
    assert meta["simulation"]["controller"] == "ssc"
    res = runner.invoke(app, ["itae", str(out), "--json", "--deg"])
    assert res.exit_code == 0
    assert json.loads(res.stdout)["units"] == "deg"


def test_bad_inputs_give_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('duration_s = "long"\n')
    cases = [
        ["simulate", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o.parquet")],
        ["simulate", EQ53, "--controller", "pid", "--out", str(tmp_path / "o.parquet")],
        ["simulate", str(bad), "--out", str(tmp_path / "o.parquet")],
        ["itae", str(tmp_path / "missing.parquet")],
    ]
    for args in cases:
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        assert "Traceback" not in res.output
        assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert not (tmp_path / "o.parquet").exists()


def test_library_does_not_import_typer():
    code = ("import sys, auvlog, auvlog.sim, auvlog.compare, auvlog.metrics;"
            "import pkgutil, importlib;"
            "[importlib.import_module(m.name) for m in pkgutil.walk_packages(auvlog.__path__, 'auvlog.')];"
            "print('typer' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
