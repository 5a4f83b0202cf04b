"""Benchmark of the motion (propulsion) fit (issue 12): the fit every ``auvlog report`` and
every ``auvlog replay`` with the TD observers runs for the misalignment.

Script, not a test: ``python benchmarks/bench_fit_motion.py [--baseline SRC] [--report]``.
On ``sample_logs/field-test-2.mcap`` (ingested with its mapping; the rows
:func:`auvlog.fit.misalignment.motion_blocks` gives, one segment):

- filter: rows/s of the compiled prediction-error filter
  :func:`auvlog.fit.propulsion.group_filter` (best of 5, both groups' mean), the vehicle
  file's constants;
- motion fit: seconds of :func:`auvlog.fit.misalignment.motion_columns` (the horizontal and
  vertical groups' MAP fits with their covariances, after a compiling warm-up on a short
  slice) and how many filter runs it made;
- ``--report``: seconds of :func:`auvlog.report.build_report` of the same log;
- ``--baseline SRC``: the same measurements, in the same run, on another source tree (e.g.
  ``git archive <commit> | tar -x -C SRC`` of the code before), in a subprocess.

The last line is ``RESULT group_filter_rows_per_s=<n> motion_fit_s=<s>
motion_fit_s_before=<s or nan> filter_runs=<n> filter_runs_before=<n or nan>
group_filter_rows_per_s_before=<n or nan> report_s=<s or nan> report_s_before=<s or nan>``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "field-test-2.mcap"
MAPPING = ROOT / "sample_logs" / "field-test-2.map.toml"


def measure(report: bool) -> dict[str, float]:
    """The measurements of the module docstring with the ``auvlog`` on ``sys.path``."""
    from auvlog.fit import propulsion
    from auvlog.fit.misalignment import motion_blocks, motion_columns
    from auvlog.fit.priors import Priors
    from auvlog.ingest import ingest
    from auvlog.model.params import pack
    from auvlog.vehicle import load_vehicle

    veh = load_vehicle()
    log = ingest(LOG, MAPPING).frame
    frames = [log.iloc[a:b] for a, b in motion_blocks(len(log))]
    segs, _ = propulsion.segments_from_frames(frames, [])
    state = propulsion.initial_state(veh, Priors())
    P = pack(veh).P
    best = []
    for spec in propulsion.GROUP_SPECS.values():
        kf = propulsion.GroupModel(spec, segs, P, state).kf
        sg = segs[0]
        N = sg.t.size
        e, s, loss = np.empty((N, 2)), np.empty((N, 2)), np.empty((N, 4))
        times = []
        for _ in range(6):  # the first compiles or loads the cache
            t0 = time.perf_counter()
            propulsion.group_filter(*spec.dofs, sg.t, sg.exo, sg.n, state.C, state.tau,
                                    float(state.lam[0]), float(state.lam[1]), state.HD, P, kf,
                                    propulsion.H_MAX, e, s, loss)
            times.append(time.perf_counter() - t0)
        best.append(N / min(times[1:]))
    motion_columns([f.iloc[:400] for f in frames], veh)  # warm-up (compiling)
    runs = [0]
    kernel = propulsion.group_filter

    def counted(*args: object) -> bool:
        runs[0] += 1
        return kernel(*args)

    propulsion.group_filter = counted
    t0 = time.perf_counter()
    motion_columns(frames, veh)
    fit_s = time.perf_counter() - t0
    propulsion.group_filter = kernel
    out = {"rows": float(sum(sg.t.size for sg in segs)), "rows_per_s": float(np.mean(best)),
           "fit_s": fit_s, "runs": float(runs[0]), "report_s": math.nan}
    if report:
        from auvlog.report import build_report

        t0 = time.perf_counter()
        build_report(LOG, veh, mapping=MAPPING)
        out["report_s"] = time.perf_counter() - t0
    return out


def _baseline(src: Path, report: bool) -> dict[str, float]:
    """:func:`measure` in a subprocess that imports ``auvlog`` from ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    args = [sys.executable, __file__, "--json"] + (["--report"] if report else [])
    out = subprocess.run(args, capture_output=True, text=True, env=env, check=True, cwd=src)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, help="source tree of the code to compare with")
    ap.add_argument("--report", action="store_true", help="also time build_report")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.json:
        print(json.dumps(measure(a.report)))
        return
    t0 = time.perf_counter()
    now = measure(a.report)
    nan = {"rows_per_s": math.nan, "fit_s": math.nan, "runs": math.nan, "report_s": math.nan}
    before = _baseline(a.baseline, a.report) if a.baseline else nan
    for name, m in (("now", now), ("before", before)):
        print(f"{name}: filter {m['rows_per_s']:.0f} rows/s, motion fit {m['fit_s']:.2f} s "
              f"({m['runs']:.0f} filter runs), report {m['report_s']:.1f} s")
    print(f"rows {now['rows']:.0f}; loadavg {Path('/proc/loadavg').read_text().strip()}; "
          f"benchmark {time.perf_counter() - t0:.0f} s")
    print(f"RESULT group_filter_rows_per_s={now['rows_per_s']:.0f} motion_fit_s={now['fit_s']:.2f}"
          f" motion_fit_s_before={before['fit_s']:.2f} filter_runs={now['runs']:.0f}"
          f" filter_runs_before={before['runs']:.0f}"
          f" group_filter_rows_per_s_before={before['rows_per_s']:.0f}"
          f" report_s={now['report_s']:.1f} report_s_before={before['report_s']:.1f}")


if __name__ == "__main__":
    main()
