"""Units shown as people write them (V, Pa, m/s, N*m) in info, CSV headers and MCAP metadata."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from auvlog.ingest import ingest_to_parquet
from auvlog.ingest.export import export_table
from auvlog.units import display_unit
from auvlog_cli.app import app


@pytest.mark.parametrize(("unit", "shown"), [
    ("kg * m ** 2 / A / s ** 3", "V"),
    ("kilogram / meter / second ** 2", "Pa"),
    ("kg * m ** 2 / s ** 2", "N*m"),
    ("kg * m / s ** 2", "N"),
    ("meter / second", "m/s"),
    ("m / s ** 2", "m/s**2"),
    ("dimensionless", "1"),
    ("m/s", "m/s"), ("rev/s", "rev/s"), ("us", "us"), ("N*m", "N*m"),
])
def test_display_unit(unit, shown):
    assert display_unit(unit) == shown


def test_extras_show_named_units_everywhere(tmp_path):
    log = tmp_path / "bat.csv"
    log.write_text("time,mv,hpa\n0,15000,1013\n0.1,15100,1014\n0.2,15200,1015\n")
    mapping = tmp_path / "bat.map.toml"
    mapping.write_text('[time]\ncolumn = "time"\nformat = "seconds"\n'
                       'start_utc = "2024-06-01T10:00:00Z"\n'
                       '[extra.V_batt]\ncolumn = "mv"\nunit = "mV"\n'
                       '[extra.p_depth_sensor]\ncolumn = "hpa"\nunit = "hPa"\n')
    pq = tmp_path / "bat.parquet"
    ingest_to_parquet(log, pq, mapping=mapping)
    res = CliRunner().invoke(app, ["info", str(pq)])
    assert res.exit_code == 0
    rows = {line.split()[0]: line.split()[1] for line in res.stdout.splitlines()[2:5]}
    assert rows == {"t": "s", "V_batt": "V", "p_depth_sensor": "Pa"}, res.stdout
    csv = export_table(pq, "csv", tmp_path / "bat.out.csv").out
    header = csv.read_text().splitlines()[0].split(",")
    assert "V_batt[V]" in header and "p_depth_sensor[Pa]" in header
    with export_table(pq, "mcap", tmp_path / "bat.mcap").out.open("rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert json.loads(meta["auvlog"]["units"])["V_batt"] == "V"


def test_tables_with_base_unit_expansions_display_named_units(tmp_path):
    import pandas as pd

    from auvlog.table import write_table

    frame = pd.DataFrame({"t": [0.0, 0.1], "V_batt": [15.0, 15.1]})
    pq = write_table(frame, tmp_path / "old.parquet",
                     units={"V_batt": "kilogram * meter ** 2 / ampere / second ** 3"})
    res = CliRunner().invoke(app, ["info", str(pq)])
    assert "V_batt       V " in res.stdout, res.stdout
    csv = export_table(pq, "csv", tmp_path / "old.csv").out
    assert csv.read_text().splitlines()[0] == "t[s],V_batt[V]"
