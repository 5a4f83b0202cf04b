"""One mapping format: the bundled tank mapping serves `auvlog ingest` and `fit thrust-curve`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from auvlog.errors import MappingError
from auvlog.fit.tank import load_mapping, load_tank
from auvlog_cli.app import app

LOGS = Path(__file__).resolve().parents[1] / "sample_logs"
TANK, MAP = LOGS / "tank-test.csv", LOGS / "tank-test.map.toml"
runner = CliRunner()


def test_the_bundled_tank_mapping_ingests_and_fits(tmp_path):
    out = tmp_path / "tank.parquet"
    res = runner.invoke(app, ["ingest", str(TANK), "--map", str(MAP), "--out", str(out)])
    assert res.exit_code == 0, res.output
    direct = runner.invoke(app, ["fit", "thrust-curve", str(TANK), "--map", str(MAP), "--json"])
    ingested = runner.invoke(app, ["fit", "thrust-curve", str(out), "--json"])
    assert direct.exit_code == 0 and ingested.exit_code == 0, direct.output + ingested.output
    a, b = json.loads(direct.stdout), json.loads(ingested.stdout)
    assert json.dumps(a["thrusters"], sort_keys=True) == json.dumps(b["thrusters"], sort_keys=True)


def test_a_log_mapping_gives_the_same_frame_as_the_column_names(tmp_path):
    by_map = load_tank(TANK, mapping=MAP)
    by_name = load_tank(TANK, id_col="thruster", rpm_col="rpm", thrust_col="thrust")
    np.testing.assert_array_equal(by_map["n"], by_name["n"])  # rpm -> rev/s once, the same way
    np.testing.assert_array_equal(by_map["F"], by_name["F"])
    assert {"t", "V", "I"} <= set(by_map.columns)


def test_tank_options_and_units_in_a_log_mapping(tmp_path):
    p = tmp_path / "t200.map.toml"
    p.write_text('[extra.n_meas]\ncolumn = "RPM"\nunit = "rpm"\n[extra.thrust_meas]\n'
                 'column = "Force (Kg f)"\nunit = "kgf"\n[tank]\nsign_column = "PWM"\n'
                 'sign_neutral = 1500.0\nexclude_zeroed = true\n')
    assert load_mapping(p) == {"rpm_col": "RPM", "speed_unit": "rpm", "thrust_col": "Force (Kg f)",
                               "thrust_unit": "kgf", "sign_col": "PWM", "sign_neutral": 1500.0,
                               "exclude_zeroed": True}


_N = '[extra.n_meas]\ncolumn = "rpm"\nunit = "rpm"\n'
_F = '[extra.thrust_meas]\ncolumn = "F"\nunit = "N"\n'


@pytest.mark.parametrize("text, field", [
    (f"{_N}", "extra"),
    (f"{_N}{_F}[tank]\nsign = 1\n", "tank.sign"),
    (f'{_N}{_F}[extra.V_meas]\ncolumn = "v"\nunit = "mV"\n', "extra.V_meas.unit"),
])
def test_bad_tank_mapping_names_the_field(tmp_path, text, field):
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(MappingError) as err:
        load_mapping(p)
    assert err.value.field == field and str(p) in str(err.value)
