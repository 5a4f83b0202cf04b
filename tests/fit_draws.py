"""A short harness draw shared by the fit tests (flown once per test session)."""

from __future__ import annotations

import atexit
import functools
import tempfile
from pathlib import Path

from auvlog.harness import DrawLog, Ranges, another_mission, draw, run_draw

SEED = 31
"""A 1 m/s draw logging voltage but no current, with K_n +4 %, a motor map 10-25 % off and
misalignment on every angle (tests assert these differences)."""
_TMP = tempfile.TemporaryDirectory(prefix="auvlog-fit-draws-")
atexit.register(_TMP.cleanup)


@functools.cache
def short_draw(seed: int = SEED, duration_s: float = 240.0) -> tuple[DrawLog, DrawLog]:
    """The draw's log and a validation log of the same vehicle on another mission."""
    d = draw(seed, Ranges(log_rates_hz=(10.0,), duration_s=duration_s))
    out = Path(_TMP.name) / f"{seed}-{duration_s:g}"
    log = run_draw(d, out / "log")
    val = run_draw(another_mission(log.draw), out / "val")
    return log, val
