"""The compiled closed loop's options: decimated logging and the batched ITAE entry point."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SCENARIOS

from auvlog.errors import ScenarioError
from auvlog.metrics import itae_table
from auvlog.sim import ItaeBatch, simulate, simulate_itae

EQ53 = SCENARIOS / "paper-eq53.toml"


def test_decimated_log_is_every_nth_row():
    """log_rate_hz keeps every control_rate / log_rate_hz-th row of the full log, unchanged."""
    full = simulate(EQ53, "smc-dob", duration_s=5.0, noise=True).frame
    run = simulate(EQ53, "smc-dob", duration_s=5.0, noise=True, log_rate_hz=10.0)
    assert run.metadata["log_rate_hz"] == 10.0
    assert run.frame.equals(full.iloc[::10].reset_index(drop=True))
    with pytest.raises(ScenarioError, match="log rate"):
        simulate(EQ53, "smc", duration_s=1.0, log_rate_hz=30.0)


@pytest.mark.parametrize("controller", ["smc", "ssc", "smc-dob"])
def test_batched_itae_equals_itae_of_the_frame(controller, vehicle):
    """One compiled call over several true vehicles gives eq. (54) of each run's frame."""
    weak = vehicle.with_values(thrusters={"C_n": tuple(0.9 * c for c in vehicle.thrusters.C_n)})
    plants = [vehicle, weak]
    for noise in (False, True):
        batch = simulate_itae(EQ53, controller, plants, vehicle=vehicle, seeds=[5, 6],
                              noise=noise, duration_s=40.0)
        assert isinstance(batch, ItaeBatch) and batch.itae.shape == (2, 4)
        assert np.isnan(batch.lost_control_at_s).all()
        for i, plant in enumerate(plants):
            frame = simulate(EQ53, controller, vehicle=vehicle, plant=plant, noise=noise,
                             seed=[5, 6][i], duration_s=40.0).frame
            expected = itae_table(frame)
            np.testing.assert_allclose(batch.itae[i], [expected[c] for c in ItaeBatch.CHANNELS],
                                       rtol=1e-9)


def test_noise_chunks_reuse_one_buffer_without_mixing_draws(vehicle, monkeypatch):
    """Draws run in chunks through one noise buffer (the last chunk shorter): each draw's ITAE
    is the one it gets alone, bit for bit."""
    import auvlog.sim.runner as runner

    monkeypatch.setattr(runner, "NOISE_CHUNK", 2)
    seeds = [3, 4, 5]
    batch = simulate_itae(EQ53, "smc-dob", [vehicle] * 3, seeds=seeds, noise=True, duration_s=5.0)
    alone = [simulate_itae(EQ53, "smc-dob", [vehicle], seeds=[s], noise=True,
                           duration_s=5.0).itae[0] for s in seeds]
    np.testing.assert_array_equal(batch.itae, alone)
    assert len({tuple(r) for r in batch.itae}) == 3


def test_batched_itae_of_a_lost_run_is_nan(vehicle):
    """Table 2's l = 0.2 m pitches the vehicle past the bounds in seconds: NaN, and when."""
    stress = SCENARIOS / "table2-stress.toml"
    batch = simulate_itae(stress, "smc-dob", [vehicle, vehicle], duration_s=10.0)
    lost_at = simulate(stress, "smc-dob", duration_s=10.0).metadata["lost_control_at_s"]
    assert lost_at is not None
    assert np.isnan(batch.itae).all()
    np.testing.assert_array_equal(batch.lost_control_at_s, [lost_at, lost_at])
    with pytest.raises(ScenarioError, match="seeds"):
        simulate_itae(stress, "smc", [vehicle], seeds=[1, 2])
