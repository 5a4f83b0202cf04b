"""A long log's report (streamed by row group, figures decimated) says what the in-memory
report says: a short log cut into several row groups, both ways."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import pytest

import auvlog.fit.misalignment as misalignment
import auvlog.report.build as build
import auvlog.report.sections as sections
import auvlog.report.stream as stream
from auvlog.report import build_report
from auvlog.sim import UNITS, simulate
from auvlog.table import write_table

REPO = Path(__file__).resolve().parents[1]
VEHICLE = REPO / "vehicles" / "auv-r.toml"


def _content(rep) -> list:
    """Every number and word of a report but its figures and the streaming notice."""
    out: list = [rep.metadata | {"refused": rep.metadata["refused"]}]
    for s in rep.sections:
        out.append((s.key, s.status, s.text, [(t.columns, t.rows, t.caption) for t in s.tables],
                    [n.message for n in s.notes if not n.message.startswith("long log")]))
    return out


@pytest.mark.parametrize("smoother", [False, True])
def test_streamed_report_has_the_in_memory_numbers(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   smoother: bool) -> None:
    run = simulate(REPO / "scenarios" / "field-test-1.toml", "smc-dob", vehicle=VEHICLE,
                   noise=True, seed=5, duration_s=60.0)
    frame = run.frame.iloc[::10].reset_index(drop=True)  # 10 Hz
    frame = frame.drop(index=range(400, 430)).reset_index(drop=True)  # a 3 s gap: 2 segments
    frame.loc[180:190, "u"] = float("nan")  # between two fit blocks
    whole = write_table(frame, tmp_path / "log.parquet",
                        units={c: UNITS[c] for c in frame.columns})
    cut = tmp_path / "cut.parquet"
    pq.write_table(pq.read_table(whole), cut, row_group_size=150)  # 4 row groups
    assert pq.ParquetFile(cut).num_row_groups == 4
    # the misalignment fit on blocks spanning row groups, display frames of every 4th row
    monkeypatch.setattr(misalignment, "MAX_MOTION_ROWS", 480)
    monkeypatch.setattr(stream, "DISPLAY_ROWS", 150)
    for plot in ("tracking", "forces", "loss"):  # figures are not compared: no Bokeh plots
        monkeypatch.setattr(sections.ix, plot, lambda *a, **k: None)
    kw = {"smoother": smoother, "controllers": ("smc",)}
    memory = build_report(cut, VEHICLE, **kw)
    monkeypatch.setattr(build, "STREAM_MIN_ROWS", 100)
    streamed = build_report(cut, VEHICLE, **kw)
    notes = [n.message for n in streamed.warnings]
    assert any(m.startswith(f"long log ({len(frame):,} rows)") and "one row in 4" in m
               for m in notes)
    assert not any(n.message.startswith("long log") for n in memory.warnings)
    assert _content(streamed) == _content(memory)
    assert ("replay + smoother" if smoother else "replay") == memory.metadata["estimates"]
