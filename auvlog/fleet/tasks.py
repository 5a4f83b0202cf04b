"""What one batch task does to one mission, on a worker: ingest, replay, fit, report.

Each step reads its inputs from the results folder, writes its output there atomically
(a killed worker leaves at most a hidden ``.*.tmp`` file, never a half-written result) and
returns a JSON-able summary for the client to record. Nothing here touches the catalogue.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from auvlog.errors import AuvlogError

T4 = (1, 2, 3, 4)
LOSS_MIN_THRUST_N = 1.0
"""Rows whose thrust C_n n|n| is below this [N] are left out of the loss per unit thrust."""


@dataclass(frozen=True)
class MissionTask:
    """One mission's work: which kinds to compute (in order), with their output paths
    relative to ``results_dir``; ``ingested`` is the ingested table's (made or to make)."""

    sha256: str
    log_path: str
    mapping_path: str | None
    vehicle_path: str
    results_dir: str
    ingested: str
    outputs: dict[str, str]
    configs: dict[str, str]


@dataclass(frozen=True)
class StepOutcome:
    """The result of one step: ``status`` "ok" or "failed" (with a one-line ``error``)."""

    sha256: str
    kind: str
    config: str
    status: str
    path: str | None
    error: str | None
    summary: dict[str, Any] | None
    elapsed_s: float


def run_mission(task: MissionTask) -> list[StepOutcome]:
    """Run the task's steps in order; a failing step fails the steps after it that need it
    (replay, fit and report need the ingested table), with the same one-line error."""
    from auvlog.vehicle import load_vehicle

    root = Path(task.results_dir)
    outcomes: list[StepOutcome] = []
    failed: str | None = None
    for kind, rel in task.outputs.items():
        t0 = time.perf_counter()
        summary: dict[str, Any] | None = None
        error = failed
        if error is None:
            try:
                veh = load_vehicle(task.vehicle_path)
                summary = STEPS[kind](task, veh, root / rel)
            except (AuvlogError, ValueError, KeyError, OSError, RuntimeError,
                    FloatingPointError, np.linalg.LinAlgError) as err:
                error = _one_line(err)
        if error is not None and kind == "ingest":
            failed = f"not ingested: {error}"
        outcomes.append(StepOutcome(task.sha256, kind, task.configs[kind],
                                    "failed" if error else "ok", None if error else rel, error,
                                    summary, time.perf_counter() - t0))
    return outcomes


def _one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0]}" if text and not isinstance(err, AuvlogError) \
        else (text[0] if text else type(err).__name__)


def _ingested(task: MissionTask) -> Path:
    return Path(task.results_dir) / task.ingested


def _ingest(task: MissionTask, veh: Any, out: Path) -> dict[str, Any]:
    from auvlog.ingest import ingest_to_parquet

    res = ingest_to_parquet(task.log_path, out, mapping=task.mapping_path, vehicle=veh)
    return {"mission": mission_summary(res.frame, res.metadata.get("start_time_utc"),
                                       res.quality.problems, res.metadata.get("rate_hz")),
            "quality": res.quality.problems}


def mission_summary(frame: pd.DataFrame, start_utc: str | None, problems: list[str],
                    rate_hz: float | None) -> dict[str, Any]:
    """Duration [s], distance [m] (path length over x, y; else the integral of |u| dt),
    rows, rate and quality of an ingested table."""
    t = frame["t"].to_numpy(dtype=float)
    if {"x", "y"} <= set(frame.columns):
        xy = frame[["x", "y"]].dropna().to_numpy(dtype=float)
        dist = float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0
    elif "u" in frame.columns and len(t) > 1:
        u = np.abs(frame["u"].to_numpy(dtype=float))
        ok = np.isfinite(u[:-1]) & np.isfinite(u[1:])
        dist = float(np.sum(np.where(ok, 0.5 * (u[:-1] + u[1:]) * np.diff(t), 0.0)))
    else:
        dist = None
    start = None if not start_utc else pd.Timestamp(start_utc).tz_convert("UTC") \
        .tz_localize(None).isoformat()
    return {"start_utc": start, "duration_s": float(t[-1] - t[0]) if len(t) else 0.0,
            "distance_m": dist, "rows": len(frame),
            "rate_hz": None if rate_hz is None else float(rate_hz),
            "quality_problems": len(problems), "quality": "; ".join(problems) or "ok"}


def _replay(task: MissionTask, veh: Any, out: Path) -> dict[str, Any]:
    from auvlog.replay import replay
    from auvlog.table import read_table, write_table

    frame, meta = read_table(_ingested(task))
    res = replay(frame, veh, smoother=True)
    write_table(res.frame, out, units=res.units,
                metadata={"start_time_utc": meta.get("start_time_utc"),
                          "replay": {**res.settings, "log": task.log_path,
                                     "vehicle": task.vehicle_path, "warnings": res.warnings}})
    return {"warnings": res.warnings, "estimates": loss_per_thrust(frame, res.frame, veh)}


def loss_per_thrust(frame: pd.DataFrame, est: pd.DataFrame, veh: Any) -> list[dict[str, Any]]:
    """Per thruster: smoothed loss per unit thrust, sum(loss_smooth_i) / sum(C_n n_i|n_i|)
    over rows with at least :data:`LOSS_MIN_THRUST_N` of thrust, and its 95 % interval from
    the smoother's std (taken as fully correlated along the mission: conservative)."""
    out = []
    for i in T4:
        col = f"loss_smooth_{i}"
        if col not in est or f"n_{i}" not in frame:
            continue
        n = frame[f"n_{i}"].to_numpy(dtype=float)
        thrust = veh.thrusters.C_n[i - 1] * n * np.abs(n)
        loss = est[col].to_numpy(dtype=float)
        std = est[f"loss_smooth_std_{i}"].to_numpy(dtype=float)
        ok = np.isfinite(loss) & np.isfinite(thrust) & (np.abs(thrust) >= LOSS_MIN_THRUST_N)
        if not ok.any():
            continue
        denom = float(np.abs(thrust[ok]).sum())
        value = float(loss[ok].sum() / denom)
        half = 1.96 * float(std[ok].sum() / denom)
        out.append({"thruster": i, "quantity": "loss_per_thrust", "value": value,
                    "ci_lo": value - half, "ci_hi": value + half, "held": False})
    return out


def _fit(task: MissionTask, veh: Any, out: Path) -> dict[str, Any]:
    from auvlog.fit.thruster import fit_thruster
    from auvlog.io import atomic_write
    from auvlog.table import read_table

    frame, _ = read_table(_ingested(task))
    fit = fit_thruster([frame], veh)
    est = []
    for i, e in sorted(fit.thrusters.items()):
        for name, v in e.values.items():
            lo, hi = e.ci95[name]
            est.append({"thruster": int(i), "quantity": name, "value": float(v),
                        "ci_lo": float(lo), "ci_hi": float(hi), "held": name in e.held})
    for name, c in fit.shared.items():
        est.append({"thruster": 0, "quantity": name, "value": float(c.value),
                    "ci_lo": float(c.ci95[0]), "ci_hi": float(c.ci95[1]),
                    "held": not c.identified})
    table = pd.DataFrame(est, columns=["thruster", "quantity", "value", "ci_lo", "ci_hi", "held"])
    atomic_write(out, lambda tmp: table.to_parquet(tmp, index=False))
    return {"warnings": [w.message for w in fit.warnings], "estimates": est}


def _report(task: MissionTask, veh: Any, out: Path) -> dict[str, Any]:
    from auvlog.report import build_report, report_summary, write_report

    rep = build_report(str(_ingested(task)), veh)
    write_report(rep, out, format="html")
    return report_summary(rep)


STEPS = {"ingest": _ingest, "replay": _replay, "fit": _fit, "report": _report}
