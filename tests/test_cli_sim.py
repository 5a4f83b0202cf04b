"""The simulate / itae / compare commands and the CLI's error contract."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO, SCENARIOS, stderr_lines
from typer.testing import CliRunner

from auvlog.metrics import itae_table
from auvlog.sim import simulate
from auvlog.sim.compare import RUNS, compare
from auvlog.table import read_table, write_table
from auvlog_cli.app import app

runner = CliRunner()
EQ53 = str(SCENARIOS / "paper-eq53.toml")


RUN_OF_LABEL = {"SMC, no uncertainty": "smc_nominal", "SMC with uncertainty": "smc",
                "SSC with uncertainty": "ssc", "SMC with dual observer": "smc_dob"}


def published_itae(duration_s: int) -> dict[tuple[str, str], dict[str, float]]:
    """docs/model.md's ITAE table for eq. (53) at ``duration_s``: (run, gain set) -> values
    in deg s^2 (angles); the gain set is '-' where the run has no gain observer."""
    lines = (REPO / "docs" / "model.md").read_text(encoding="utf-8").splitlines()
    start = lines.index(f"| run ({duration_s} s) | gain set | u | psi | theta | z |")
    out = {}
    for line in lines[start + 2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or cells[0] not in RUN_OF_LABEL:
            break
        gain = "-" if cells[1] == "–" else cells[1]
        out[(RUN_OF_LABEL[cells[0]], gain)] = {
            k: float(v.replace(",", "")) for k, v in zip(("u", "psi", "theta", "z"), cells[2:],
                                                          strict=True)}
    assert len(out) == 5, out
    return out


def test_compare_json_has_the_documented_shape():
    """The JSON of docs/scenarios.md, and the values docs/model.md publishes (0.5 %)."""
    res = runner.invoke(app, ["compare", EQ53, "--json", "--deg"])
    assert res.exit_code == 0, res.output
    obj = json.loads(res.stdout)
    assert set(obj) == {"scenario", "duration_s", "units", "control_law", "gain_set",
                        "saturation", "itae", "lost_control_at_s", "lost_control"}
    assert obj["duration_s"] == 600.0 and obj["units"] == "deg"
    assert obj["gain_set"] == "designed" and obj["saturation"] is False
    assert set(obj["itae"]) == set(obj["lost_control_at_s"]) == set(RUN_OF_LABEL.values())
    published = published_itae(600)
    for name, row in obj["itae"].items():
        assert obj["lost_control_at_s"][name] is None, name  # a diverged run fails here
        assert set(row) == {"u", "psi", "theta", "z"}
        gain = "designed" if name == "smc_dob" else "-"
        for k, v in row.items():
            assert v == pytest.approx(published[(name, gain)][k], rel=5e-3), (name, k)


def test_published_itae_tables():
    """Both of docs/model.md's tables (600 s and 1000 s), both gain sets, from 1000 s runs
    (a run is causal: its first 600 s are the 600 s run)."""
    tables = {600: published_itae(600), 1000: published_itae(1000)}
    for (name, gain), _ in tables[1000].items():
        controller, unc = RUNS[name]
        frame = simulate(EQ53, controller, uncertainty=unc, duration_s=1000.0,
                         gain_observer=None if gain == "-" else gain).frame
        for duration, table in tables.items():
            got = itae_table(frame[frame["t"] <= duration + 1e-9], degrees=True)
            for k, v in table[(name, gain)].items():
                assert got[k] == pytest.approx(v, rel=5e-3), (duration, name, gain, k)


def test_table2_stress_reports_divergence():
    """Table 2's l = 0.2 m: plain SMC and the dual observer lose control at 2.18 s (pitch past
    80 deg), said instead of an ITAE; S-plane keeps control."""
    obj = compare(SCENARIOS / "table2-stress.toml", duration_s=10.0, gain_set="paper")
    assert obj["gain_set"] == "paper"
    for name in ("smc", "smc_dob"):
        assert obj["itae"][name] is None
        assert obj["lost_control_at_s"][name] == pytest.approx(2.18, abs=0.02)
        assert "theta" in obj["lost_control"][name]
    for name in ("smc_nominal", "ssc"):
        assert obj["lost_control_at_s"][name] is None
        assert all(np.isfinite(v) for v in obj["itae"][name].values())
    res = runner.invoke(app, ["compare", str(SCENARIOS / "table2-stress.toml"), "--duration",
                              "5"])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.stdout.splitlines() if "lost control at t = 2.18 s" in ln]
    assert [ln.split("  ")[0] for ln in lines] == ["SMC with uncertainty", "SMC with observer"]
    bad = runner.invoke(app, ["compare", EQ53, "--gain-set", "table2"])
    assert bad.exit_code == 2 and "gain set" in bad.stderr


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
    obj = json.loads(res.stdout)
    assert obj["units"] == "deg" and obj["lost_control_at_s"] is None
    assert obj["itae"] == obj["itae_over_finite"] and set(obj["coverage"].values()) == {1.0}
    # a gap of NaN samples: no ITAE, but the ITAE over the finite samples and its coverage
    frame.loc[(frame["t"] > 5.0) & (frame["t"] < 10.0), "psi"] = float("nan")
    gappy = tmp_path / "gappy.parquet"
    write_table(frame, gappy, units=meta["units"])
    obj = json.loads(runner.invoke(app, ["itae", str(gappy), "--json"]).stdout)
    assert obj["itae"]["psi"] is None and obj["itae"]["u"] is not None
    assert obj["coverage"]["psi"] == pytest.approx(0.75, abs=0.01)
    assert obj["itae_over_finite"]["psi"] > 0
    text = runner.invoke(app, ["itae", str(gappy)]).stdout
    psi_line = next(line for line in text.splitlines() if line.split()[:1] == ["psi"])
    assert float(psi_line.split()[1]) == pytest.approx(obj["itae_over_finite"]["psi"], rel=1e-3)
    assert "over 75.0 % of the span only" in psi_line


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
        assert len(stderr_lines(res.stderr)) == 1, res.stderr
    assert not (tmp_path / "o.parquet").exists()


def test_library_does_not_import_typer():
    code = ("import sys, auvlog, auvlog.sim, auvlog.sim.compare, auvlog.metrics;"
            "import pkgutil, importlib;"
            "[importlib.import_module(m.name) for m in pkgutil.walk_packages(auvlog.__path__, 'auvlog.')];"
            "print('typer' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
