"""``auvlog replay``: the paper's observers and the offline smoother over a log."""

from __future__ import annotations

import math
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import typer

from auvlog_cli.common import echo, echo_json, handle_errors, naming, note
from auvlog_cli.helpfmt import Command


class Only(StrEnum):
    gain = "gain"
    td = "td"


class GainSet(StrEnum):
    designed = "designed"
    paper = "paper"


def _fmt(x: float) -> str:
    return "nan" if not math.isfinite(x) else f"{x:.4g}"


def _summary(res: Any, fit: Any) -> str:
    lines = [f"{len(res.frame)} samples, {res.settings['segments']} segment(s); "
             f"gain observer Q_m: {res.q_m_source or 'not run'}"]
    for c in [c for c in res.units if c.startswith(("d_hat_", "loss_hat_", "F_hat_",
                                                   "loss_smooth_", "F_smooth_"))
              and "std" not in c]:
        mean, std = res.column_stats().get(c, (math.nan, math.nan))
        unit = res.units.get(c, "")
        rm = res.rmse.get(c)
        extra = f"   RMSE vs truth {_fmt(rm)} {unit}" if rm is not None else ""
        lines.append(f"  {c:<15} mean {_fmt(mean)} {unit}  std {_fmt(std)}{extra}")
    if res.settings.get("loss_truth"):
        lines.append(f"loss RMSE against: {res.settings['loss_truth']}")
    if res.smoother is not None:
        st = res.smoother.settings
        lines.append(f"smoother ({st['estimand']}; ESC {st['esc']}, q_Delta "
                     + ", ".join(f"{q:.3g}" for q in st["q_loss"]) + " N^2/s):")
        lines.extend("  " + n for n in res.smoother.observability.notes)
    if fit is not None:
        lines.append(f"misalignment wrench map A (d = A T, rows/cols X Z M N, {fit.regressor} "
                     "regressor), +- 1 std:")
        for r, name in enumerate(("X", "Z", "M", "N")):
            lines.append(f"  {name}: " + "  ".join(
                f"{fit.A[r, c]:+.4f}+-{fit.A_std[r, c]:.4f}" for c in range(4)))
        for i in range(8):
            tag = "" if fit.identifiable_gamma[i] else "  (not identifiable)"
            lines.append(f"  gamma_{i + 1} = {fit.gamma_rad[i]:+.4f} +- "
                         f"{_fmt(fit.gamma_std[i])} rad{tag}")
        lines.extend("  " + n for n in fit.notes)
    lines.extend("warning: " + w for w in res.warnings)
    return "\n".join(lines)


def replay_cmd(
    log: Annotated[Path, typer.Argument(help="canonical log (Parquet) or simulator run")],
    vehicle: Annotated[Path, typer.Option("--vehicle", help="vehicle file (TOML)")],
    out: Annotated[Path, typer.Option("--out", help="estimates (Parquet, with units)")],
    only: Annotated[Only | None, typer.Option(help="run just one observer family")] = None,
    smoother: Annotated[bool, typer.Option(help="also run the offline EKF+RTS smoother")] = True,
    gain_set: Annotated[GainSet, typer.Option(help="gain-observer gains")] = GainSet.designed,
    max_gap: Annotated[float, typer.Option(help="s; longer gaps restart the observers")] = 1.0,
    as_json: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    write_vehicle: Annotated[Path | None, typer.Option(
        help="write the vehicle with the fitted misalignment here")] = None,
    truth: Annotated[Path | None, typer.Option(
        help="truth table (t, loss_true_i, d_true_*, F_i; e.g. sample_logs/*.truth.parquet) "
             "to score the estimates against (simulator runs carry their truth)")] = None,
) -> None:
    """Replay the TD (29-32) and gain (43) observers, smooth the thrust loss, fit misalignment."""
    import numpy as np
    import pandas as pd

    from auvlog.errors import AuvlogError, OptionError
    from auvlog.fit.misalignment import (
        D_COLS,
        FIT_COLUMNS,
        misalignment_from_replay,
        motion_blocks,
    )
    from auvlog.io import check_outputs, transaction
    from auvlog.replay import replay_file, truth_columns
    from auvlog.table import read_metadata, read_spans, read_table
    from auvlog.validate import Check
    from auvlog.vehicle import load_vehicle
    from auvlog.vehicle import write_vehicle as _write_vehicle

    Check(OptionError).number(max_gap, "--max-gap", positive=True, allow_inf=True)
    check_outputs({"--out": out, "--write-vehicle": write_vehicle}, (log, vehicle, truth))
    pf, log_meta = read_metadata(log)
    columns = pf.schema_arrow.names
    veh = load_vehicle(vehicle)
    truth_frame = None
    if truth is not None:
        with naming(truth):
            truth_frame = read_table(truth)[0]
            truth_columns(truth_frame, columns)
    commanded = all(c in columns for c in ("X", "Z", "M", "N"))
    if write_vehicle is not None and (only == Only.gain or not commanded):
        raise OptionError("no misalignment fit without the TD observers and the commanded "
                          "forces X, Z, M, N", path=log, field="--write-vehicle")

    def progress(msg: str) -> None:
        if not as_json:
            note(msg)

    def fit_of(frame: Any, est: Any, res: Any, rows: int | None = None) -> Any:
        if only == Only.gain or not commanded:
            return None
        try:
            return misalignment_from_replay(frame, est, veh, rows=rows)
        except (AuvlogError, ValueError, np.linalg.LinAlgError) as err:
            res.warnings.append(f"misalignment fit skipped: {err}")
        return None

    meta = {"start_time_utc": log_meta.get("start_time_utc"),
            "truth": None if truth is None else str(truth),
            "replay": {"log": str(log), "vehicle": str(vehicle)}}
    opts = {"only": only.value if only else None, "gain_set": gain_set.value,
            "max_gap_s": max_gap, "progress": progress}
    fits: list[Any] = []
    with transaction():  # the vehicle and the table, both or neither
        def with_fit(res: Any) -> dict[str, Any]:
            # the rows and columns the fit reads, while the estimates wait on disk
            n = len(res.frame)
            spans = motion_blocks(n)
            part = read_spans(pf, log, [c for c in columns if c in FIT_COLUMNS], spans)
            est = pd.concat([res.frame.iloc[a:b] for a, b in spans], ignore_index=True)
            fits.append(fit_of(part, est, res, n))
            return meta

        with naming(log):
            res = replay_file(log, veh, out, truth=truth_frame, metadata=with_fit,
                              keep=D_COLS, smoother=smoother and only != Only.td, **opts)
        fit = fits[0]
        if write_vehicle is not None and fit is None:
            raise OptionError("no misalignment fit (it needs the TD observers and X, Z, M, N; "
                              "see the warnings without --write-vehicle)", path=log,
                              field="--write-vehicle")
        if write_vehicle is not None:
            _write_vehicle(fit.supported_vehicle(veh, source=str(log)), write_vehicle)
    if as_json:
        echo_json({
            "log": str(log), "out": str(out), "samples": len(res.frame),
            "settings": res.settings, "q_m_source": res.q_m_source, "rmse": res.rmse,
            "smoother": None if res.smoother is None else {
                **res.smoother.settings,
                "observability": res.smoother.observability.to_dict()},
            "misalignment": None if fit is None else fit.to_dict(),
            "input_issues": [str(iss) for iss in res.input_issues],
            "warnings": res.warnings,
        })
    else:
        echo(_summary(res, fit))
        echo(f"wrote {out}")
        if write_vehicle is not None:
            echo(f"wrote {write_vehicle}")


def register(app: typer.Typer) -> None:
    """Add the ``replay`` command."""
    app.command("replay", cls=Command)(handle_errors(replay_cmd))
