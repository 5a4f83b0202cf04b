"""The campaign page's figure: round ticks on its log axes, held/lost counts in its legend."""

from __future__ import annotations

import numpy as np
import pandas as pd

from auvlog.fleet.campaign import AXIS_UNITS
from auvlog.fleet.pages import _log_ticks, campaign_figure


def test_log_ticks_are_round_and_few() -> None:
    assert _log_ticks(1400.0, 1700.0) == ([1500.0, 1600.0], ["1,500", "1,600"])
    assert _log_ticks(400.0, 25_000.0)[1] == ["500", "1,000", "2,000", "5,000", "10,000",
                                              "20,000"]
    assert _log_ticks(1e-3, 1e5)[1] == ["0.001", "0.1", "10", "1,000", "100,000"]
    assert _log_ticks(0.5, 0.9) == ([0.58, 0.67, 0.78], ["0.58", "0.67", "0.78"])


def test_campaign_figure_legend_counts_held_and_lost() -> None:
    rng = np.random.default_rng(0)
    rows = []
    for ctl, lost in (("smc", 3), ("smc-dob", 0)):
        for d in range(10):
            rows.append({"controller": ctl, "draw": d, "error": None,
                         "lost_control_at_s": 4.0 if d < lost else np.nan,
                         **{f"itae_{a}": 1500.0 * rng.uniform(0.9, 1.1) for a in AXIS_UNITS}})
    fig = campaign_figure(pd.DataFrame(rows), AXIS_UNITS)
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "smc: 7 held, 3 lost", "smc-dob: 10 held, 0 lost"]
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert labels and all(lab.replace(",", "").isdigit() for lab in labels)
    assert not any(t.get_text() for t in ax.get_xminorticklabels())
