"""The mission catalogue: content-hash keys, versions, the sandboxed --where, the CLI."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from auvlog.fleet.catalog import Catalog, check_where, expand_paths
from auvlog.fleet.errors import CatalogError
from auvlog_cli.app import app

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_logs"
runner = CliRunner()


def _short_log(folder: Path, name: str, rows: int) -> Path:
    """The first ``rows`` rows of field test 1, with its mapping beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    lines = (SAMPLES / "field-test-1.csv").read_text().splitlines(keepends=True)
    log = folder / f"{name}.csv"
    log.write_text("".join(lines[: rows + 1]))
    shutil.copy(SAMPLES / "field-test-1.map.toml", folder / f"{name}.map.toml")
    return log


def test_add_is_idempotent_and_a_changed_file_is_a_new_version(tmp_path):
    log = _short_log(tmp_path / "logs", "dive", 200)
    with Catalog(tmp_path / "c.duckdb") as cat:
        first = cat.add([tmp_path / "logs"])
        assert [r["version"] for r in first.added] == [1]
        assert first.added[0]["mapping_path"].endswith("dive.map.toml")
        again = cat.add([log, str(tmp_path / "logs" / "*.csv")])
        assert again.added == [] and again.unchanged == [str(log.resolve())]
        log.write_text(log.read_text() + "\n")
        second = cat.add([log])
        assert [r["version"] for r in second.added] == [2]
        m = cat.missions()
        assert len(m) == 2
        assert m.set_index("version")["current"].to_dict() == {1: False, 2: True}
        assert cat.mission("dive")["version"] == 2
        assert cat.mission(first.added[0]["sha256"][:10])["version"] == 1


def test_expand_paths_errors(tmp_path):
    with pytest.raises(CatalogError, match="no such file"):
        expand_paths([tmp_path / "absent"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(CatalogError, match="no log files"):
        expand_paths([tmp_path / "empty"])
    assert {p.name for p in expand_paths([SAMPLES])} == {
        "field-test-1.csv", "field-test-2.mcap", "tank-test.csv"}


@pytest.mark.parametrize("where", [
    "1=1; DROP TABLE logs",
    "name IN (SELECT * FROM read_csv('/etc/passwd'))",
    "1=1) UNION SELECT sha256 FROM logs --",
    "no_such_column > 1",
    "getenv('HOME') IS NOT NULL",
    "name IN (SELECT name FROM missions) ORDER BY 1",
])
def test_where_is_one_sandboxed_expression(tmp_path, where):
    with Catalog(tmp_path / "c.duckdb") as cat:
        cat.add([SAMPLES])
        with pytest.raises(CatalogError, match="--where"):
            cat.missions(where)
        assert len(cat.missions()) == 3  # nothing dropped
        assert list(cat.missions("format = 'mcap'")["name"]) == ["field-test-2"]


def test_where_expressions(tmp_path):
    with Catalog(tmp_path / "c.duckdb") as cat:
        cat.add([SAMPLES])
        assert check_where(cat.con, "format = 'csv'").startswith("SELECT * FROM missions")
        assert len(cat.missions("lower(name) LIKE 'field%' AND size_bytes > 1e6")) == 2
        assert len(cat.missions("ingest IS NULL -- not ingested yet")) == 3


def test_cli_catalog(tmp_path):
    cat = tmp_path / "c.duckdb"
    res = runner.invoke(app, ["catalog", "add", str(SAMPLES), "--catalog", str(cat)])
    assert res.exit_code == 0, res.output
    assert "3 added, 0 unchanged" in res.output
    res = runner.invoke(app, ["catalog", "add", str(SAMPLES), "--catalog", str(cat)])
    assert "0 added, 3 unchanged" in res.output
    res = runner.invoke(app, ["catalog", "list", "--catalog", str(cat), "--json"])
    assert res.exit_code == 0
    rows = json.loads(res.output)
    assert {r["name"] for r in rows} == {"field-test-1", "field-test-2", "tank-test"}
    assert all(r["ingest"] is None for r in rows)
    res = runner.invoke(app, ["catalog", "show", "field-test-2", "--catalog", str(cat)])
    assert res.exit_code == 0 and "mcap" in res.output


@pytest.mark.parametrize("args, message", [
    (["catalog", "list", "--where", "1=1; DROP TABLE logs"], "--where"),
    (["catalog", "show", "nothing"], "no mission"),
    (["catalog", "add", "absent-folder"], "absent-folder: no such file"),
])
def test_cli_errors_are_one_line(tmp_path, args, message):
    cat = tmp_path / "c.duckdb"
    runner.invoke(app, ["catalog", "add", str(SAMPLES), "--catalog", str(cat)])
    res = runner.invoke(app, [*args, "--catalog", str(cat)])
    assert res.exit_code == 2
    assert message in res.output and len(res.output.strip().splitlines()) == 1


def test_missing_catalog_is_an_error(tmp_path):
    res = runner.invoke(app, ["catalog", "list", "--catalog", str(tmp_path / "none.duckdb")])
    assert res.exit_code == 2 and "no catalogue here" in res.output
    assert not (tmp_path / "none.duckdb").exists()


def test_fleet_library_imports_no_typer():
    code = ("import sys, auvlog.fleet.catalog, auvlog.fleet.batch, auvlog.fleet.tasks; "
            "print('typer' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
