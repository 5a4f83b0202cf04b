"""Property tests of the input and output layers (issue 11), with hypothesis: any Parquet
metadata, any mutation of a vehicle or scenario file and any MCAP record either loads or
raises the input's one-line :class:`~auvlog.errors.AuvlogError`, never anything else; a
vehicle with hostile strings and provenance always writes a file that loads back equal."""

from __future__ import annotations

import copy
import datetime as dt
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from conftest import REPO
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import Writer

from auvlog.errors import AuvlogError, ScenarioError, VehicleFileError
from auvlog.ingest import info, ingest
from auvlog.ingest.export import export_table
from auvlog.io import toml_dumps
from auvlog.sim.scenario import scenario_from_dict
from auvlog.table import read_table, write_table
from auvlog.vehicle import load_vehicle, vehicle_from_dict, vehicle_to_toml, write_vehicle

FAST = settings(max_examples=40, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])
VEHICLE = tomllib.loads((REPO / "vehicles" / "auv-r.toml").read_text())
SCENARIO = tomllib.loads((REPO / "scenarios" / "field-test-1.toml").read_text())


def _one_line(err: AuvlogError) -> None:
    assert "\n" not in str(err), str(err)


# ----------------------------------------------------------------------------- values
json_scalars = st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70),
                         st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12))
json_values = st.recursive(json_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12)
toml_scalars = st.one_of(
    st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(allow_nan=False),
    st.text(), st.dates(), st.times(),
    st.datetimes(timezones=st.sampled_from([None, dt.UTC]),
                 min_value=dt.datetime(1000, 1, 1), max_value=dt.datetime(9000, 1, 1)))
toml_values = st.recursive(toml_scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=10), inner, max_size=4)),
    max_leaves=16)
"""TOML values without NaN (NaN != NaN would defeat the equality of a round trip)."""


def _paths(table: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for key, value in table.items():
        out.append((*prefix, key))
        if isinstance(value, dict):
            out += _paths(value, (*prefix, key))
    return out


def _mutated(base: dict[str, Any], path: tuple[str, ...], value: Any) -> dict[str, Any]:
    data = copy.deepcopy(base)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


# ----------------------------------------------------------------------------- Parquet
KNOWN_KEYS = ("units", "start_time_utc", "rate_hz", "quality", "source", "replay",
              "simulation", "mapping_resolved")
metadata = st.one_of(
    json_values,
    st.dictionaries(st.sampled_from(KNOWN_KEYS), json_values, max_size=4),
    st.fixed_dictionaries({"quality": st.dictionaries(st.sampled_from(
        ["gaps", "problems", "empty_cells", "rows_read", "range_limits", "clock_jumps",
         "gap_threshold_s"]), json_values, max_size=3)}),
)


@pytest.fixture(scope="module")
def small_table(tmp_path_factory: pytest.TempPathFactory) -> pa.Table:
    t = np.arange(20) * 0.1
    path = write_table(pd.DataFrame({"t": t, "u": np.sin(t), "psi": np.cos(t)}),
                       tmp_path_factory.mktemp("meta") / "small.parquet")
    return pq.read_table(path)


@FAST
@given(meta=metadata)
def test_any_parquet_metadata_loads_or_is_one_error(meta: Any, small_table: pa.Table,
                                                    tmp_path: Path) -> None:
    path = tmp_path / "m.parquet"
    raw = json.dumps(meta).encode()
    pq.write_table(small_table.replace_schema_metadata({b"auvlog": raw}), path)
    try:
        read_table(path)
    except AuvlogError as err:
        _one_line(err)
        return
    info(path)  # what was accepted works downstream
    export_table(path, "csv", tmp_path / "m.csv")
    export_table(path, "mcap", tmp_path / "m.mcap")


# ----------------------------------------------------------------------------- vehicle
@FAST
@given(data=st.data())
def test_any_vehicle_mutation_loads_or_is_one_error(data: st.DataObject) -> None:
    path = data.draw(st.sampled_from(_paths(VEHICLE)))
    value = data.draw(st.one_of(toml_values, st.floats(allow_nan=True)))
    try:
        vehicle = vehicle_from_dict(_mutated(VEHICLE, path, value), "v.toml")
    except VehicleFileError as err:
        _one_line(err)
        assert "v.toml" in str(err)
        return
    vehicle_from_dict(tomllib.loads(vehicle_to_toml(vehicle)), "again.toml")


@settings(max_examples=60, deadline=None)
@given(name=st.text(), description=st.text(),
       provenance=st.dictionaries(st.text(), toml_values, max_size=5))
def test_vehicle_with_hostile_strings_round_trips(name: str, description: str,
                                                  provenance: dict[str, Any]) -> None:
    """Was: raw newlines, control characters and unquoted keys written as they came."""
    vehicle = load_vehicle().with_values(provenance=provenance)
    vehicle = type(vehicle)(**{**vehicle.__dict__, "name": name, "description": description})
    back = vehicle_from_dict(tomllib.loads(vehicle_to_toml(vehicle)), vehicle.source)
    assert back == vehicle


def test_written_vehicle_loads_from_disk(tmp_path: Path) -> None:
    vehicle = load_vehicle().with_values(provenance={
        "a b": {"c\nd": ["x\x00y", {"k": dt.datetime(2020, 1, 2, 3, 4, 5, tzinfo=dt.UTC)}]},
        "empty": {}, "\u202e": "\ufeff"})
    path = write_vehicle(vehicle, tmp_path / "v.toml")
    assert load_vehicle(path).provenance == vehicle.provenance


def test_toml_dumps_refuses_what_toml_cannot_hold() -> None:
    with pytest.raises(TypeError, match=r"x\[1\]"):
        toml_dumps({"x": [1, None]})
    with pytest.raises(TypeError):
        toml_dumps({"x": object()})


# ----------------------------------------------------------------------------- scenario
@FAST
@given(data=st.data())
def test_any_scenario_mutation_loads_or_is_one_error(data: st.DataObject) -> None:
    path = data.draw(st.sampled_from(_paths(SCENARIO)))
    value = data.draw(st.one_of(toml_values, st.floats(allow_nan=True)))
    where = str(REPO / "scenarios" / "x.toml")
    try:
        sc = scenario_from_dict(_mutated(SCENARIO, path, value), where)
    except ScenarioError as err:
        _one_line(err)
        assert "x.toml" in str(err)
        return
    table = sc.setpoint_table(np.linspace(0.0, sc.duration_s, 11))
    assert table.shape == (11, 11)


def test_a_key_with_a_newline_is_named_on_one_line() -> None:
    """The case hypothesis found: a TOML key "\n" (quoted keys may hold one) under
    [uncertainty] is an unknown key, named with the newline escaped."""
    mutated = copy.deepcopy(SCENARIO)
    mutated.setdefault("uncertainty", {})["\n"] = False
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(mutated, str(REPO / "scenarios" / "x.toml"))
    _one_line(err.value)
    assert "x.toml: uncertainty.\\n: unknown key" in str(err.value)


# ----------------------------------------------------------------------------- MCAP
payloads = st.one_of(
    st.binary(max_size=40),
    st.dictionaries(st.sampled_from(["u", "psi", "t", "x"]), json_values, max_size=3).map(
        lambda d: json.dumps(d).encode()),
    st.floats(allow_nan=True).map(lambda x: json.dumps({"u": x}).encode()),
    st.just(b'{"u": 1e999}'), st.just(b'{"u": ' + b"[" * 5000 + b"]" * 5000 + b"}"),
)
records = st.lists(st.tuples(st.integers(0, 2**64 - 1), payloads), min_size=1, max_size=5)


@FAST
@given(topic=st.text(max_size=12), encoding=st.sampled_from(["json", "cdr", "x"]),
       recs=records)
def test_any_mcap_records_load_or_are_one_error(topic: str, encoding: str,
                                                recs: list[tuple[int, bytes]],
                                                tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        cid = w.register_channel(topic, encoding, w.register_schema("s", "jsonschema", b"{}"))
        for seq, (log_time, data) in enumerate(recs):
            w.add_message(cid, log_time=log_time, publish_time=log_time, sequence=seq,
                          data=data)
        w.finish()
    for read in (info, ingest):
        try:
            result = read(path)
        except AuvlogError as err:
            _one_line(err)
            continue
        if read is ingest:
            assert math.isfinite(float(result.frame["t"].iloc[-1]))
