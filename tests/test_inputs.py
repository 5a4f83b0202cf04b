"""auvlog.observers.inputs.check_inputs: channels that cannot be right, by kind (the speed
and voltage checks are also exercised through the smoother in test_replay_smoother.py)."""

from __future__ import annotations

import numpy as np
import pytest

from auvlog.observers.inputs import LogSource, check_inputs
from auvlog.sim import simulate
from auvlog.vehicle import load_vehicle


@pytest.fixture(scope="module")
def log():
    return simulate("scenarios/field-test-1.toml", duration_s=60.0, noise=True, seed=5501).frame


def _one_inf(x):
    x = x.copy()
    x.iloc[100] = np.inf
    return x


@pytest.mark.parametrize(("channel", "spoil", "who", "message"), [
    ("u", lambda x: 60.0 * x, (1, 2, 3, 4), "|u| reaches 72.4 (SI), beyond 10"),
    ("T_pd_2", lambda x: 100.0 * x, (2,), "|T_pd| reaches 665 N, more than 3 x the thrust limit"),
    ("I_3", lambda x: 100.0 * x, (3,), "|I| reaches 5.58e+03 A, more than 3 x the 69.4 A"),
    ("w", lambda x: x * np.nan, (1, 2, 3, 4), "it has no finite value"),
    ("q", _one_inf, (1, 2, 3, 4), "1 infinite values"),
])
def test_each_kind_of_impossible_channel(log, channel, spoil, who, message):
    vehicle = load_vehicle()
    assert check_inputs(log, vehicle) == []
    issues = check_inputs(log.assign(**{channel: spoil(log[channel])}), vehicle)
    assert [(x.channel, x.thrusters) for x in issues] == [(channel, who)]
    assert issues[0].message.startswith(message)


def test_a_few_outliers_are_not_an_impossible_channel(log):
    """The magnitude checks read the 99th percentile: 0.5 % of absurd rows pass."""
    n = log["n_1"].to_numpy().copy()
    n[:: 200] *= 60.0
    assert check_inputs(log.assign(n_1=n), load_vehicle()) == []


def test_read_from_parquet_a_few_columns_at_a_time(log, tmp_path):
    """From a Parquet file (:class:`LogSource`, a few columns read at a time) the issues, and
    their order, are those of the log in memory: several kinds over several thrusters."""
    from auvlog import table
    from auvlog.sim import UNITS

    bad = log.assign(u=60.0 * log["u"], n_2=0.0 * log["n_2"], n_3=-log["n_3"],
                     V_4=0.0 * log["V_4"], T_pd_1=_one_inf(log["T_pd_1"]), q=_one_inf(log["q"]))
    table.write_table(bad, tmp_path / "bad.parquet", units={c: UNITS[c] for c in bad.columns})
    pf, _ = table.read_metadata(tmp_path / "bad.parquet")
    want = check_inputs(bad, load_vehicle())
    assert {x.channel for x in want} == {"u", "n_2", "n_3", "V_4", "T_pd_1", "q"}
    assert check_inputs(LogSource(parquet=(pf, str(tmp_path / "bad.parquet"))),
                        load_vehicle()) == want
