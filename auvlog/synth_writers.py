"""Write realistic *foreign* logs from a canonical SI frame (e.g. a simulator run).

The files look like what a vehicle's own logger writes, so ingest is exercised on foreign
names, units and defects. Each writer also writes the TOML mapping that ingests it:

* :func:`write_vehicle_logger_csv`: foreign column names, knots, degrees 0..360, rpm, mV,
  ms epoch timestamps, a few empty cells, a 2 s gap and duplicated timestamps;
* :func:`write_multirate_mcap`: JSON topics at 20 Hz, 10 Hz and on change;
* :func:`write_tank_csv`: a bollard (tank) test, one row per steady point per thruster.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
from mcap.writer import Writer

from auvlog.io import atomic_path, atomic_write_text
from auvlog.schema import N_THRUSTERS
from auvlog.utc import parse_utc

KNOT = 1852.0 / 3600.0  # m/s
GAP_S = 2.0
_T = range(1, N_THRUSTERS + 1)

# canonical -> (foreign column, unit, factor from SI to that unit, decimals)
_CSV_COLUMNS: dict[str, tuple[str, str, float, int]] = {
    "u": ("spd_kn", "knot", 1 / KNOT, 4),
    "v": ("sway_mps", "m/s", 1.0, 4),
    "w": ("heave_mps", "m/s", 1.0, 4),
    "q": ("pitch_rate_dps", "deg/s", np.degrees(1.0), 3),
    "r": ("yaw_rate_dps", "deg/s", np.degrees(1.0), 3),
    "x": ("north_m", "m", 1.0, 3),
    "y": ("east_m", "m", 1.0, 3),
    "z": ("depth_m", "m", 1.0, 3),
    "theta": ("pitch_deg", "deg", np.degrees(1.0), 3),
    "psi": ("hdg_deg", "deg", np.degrees(1.0), 2),
    **{f"n_{i}": (f"rpm_{i}", "rpm", 60.0, 1) for i in _T},
    **{f"T_pd_{i}": (f"thr_cmd_{i}_N", "N", 1.0, 3) for i in _T},
    **{f"V_{i}": (f"mot_{i}_mV", "mV", 1000.0, 0) for i in _T},
    **{f"I_{i}": (f"mot_{i}_A", "A", 1.0, 3) for i in _T},
    "X": ("ctl_fx_N", "N", 1.0, 3),
    "Z": ("ctl_fz_N", "N", 1.0, 3),
    "M": ("ctl_my_Nm", "N*m", 1.0, 3),
    "N": ("ctl_mz_Nm", "N*m", 1.0, 3),
    "u_d": ("sp_speed_kn", "knot", 1 / KNOT, 3),
    "psi_d": ("sp_hdg_deg", "deg", np.degrees(1.0), 2),
    "z_d": ("sp_depth_m", "m", 1.0, 3),
    "theta_d": ("sp_pitch_deg", "deg", np.degrees(1.0), 3),
}
_HEADINGS = ("psi", "psi_d")


def _toml_str(s: str) -> str:
    return json.dumps(s)


def _to_heading_deg(rad: np.ndarray) -> np.ndarray:
    """Radians -> compass degrees in [0, 360)."""
    return np.mod(np.degrees(rad), 360.0)


def write_vehicle_logger_csv(frame: pd.DataFrame, csv_path: str | Path, map_path: str | Path,
                             start_utc: str, seed: int = 0) -> tuple[Path, Path]:
    """Write ``frame`` as a vehicle-logger CSV plus its mapping; returns both paths.

    Defects, all counted by ingest: a 2 s gap (rows removed) near 40 % of the run, 3
    duplicated rows (same timestamp) and 5 empty cells.
    """
    rng = np.random.default_rng(seed)
    t = frame["t"].to_numpy(dtype=float)
    start_ms = parse_utc(start_utc) // 10**6
    out = {"stamp_ms": start_ms + np.round(t * 1000).astype(np.int64)}
    used = [c for c in _CSV_COLUMNS if c in frame.columns]
    for c in used:
        col, _, k, dec = _CSV_COLUMNS[c]
        vals = frame[c].to_numpy(dtype=float)
        vals = _to_heading_deg(vals) if c in _HEADINGS else vals * k
        out[col] = np.round(vals, dec)
    df = pd.DataFrame(out)
    if t[-1] - t[0] > 3 * GAP_S:
        g0 = t[0] + 0.4 * (t[-1] - t[0])
        df = df[~((t >= g0) & (t < g0 + GAP_S))]
    dup = np.sort(rng.choice(np.arange(1, len(df) - 1), size=3, replace=False))
    df = pd.concat([df, df.iloc[dup]]).sort_index(kind="stable").reset_index(drop=True)
    df = df.astype({c: float for c in df.columns if c != "stamp_ms"})
    cols = [c for c in df.columns if c != "stamp_ms"]
    for row in rng.choice(np.arange(1, len(df) - 1), size=5, replace=False):
        df.iat[int(row), df.columns.get_loc(cols[rng.integers(len(cols))])] = np.nan
    with atomic_path(csv_path) as tmp:
        df.to_csv(tmp, index=False, na_rep="")
    lines = [
        "# Mapping for the vehicle logger CSV (written by auvlog.synth_writers).",
        "[time]", 'column = "stamp_ms"', 'format = "epoch_ms"', "",
        "[resample]", "max_gap_s = 1.0", "",
    ]
    for c in used:
        col, unit, _, _ = _CSV_COLUMNS[c]
        lines += [f"[channels.{c}]", f"column = {_toml_str(col)}", f"unit = {_toml_str(unit)}", ""]
    atomic_write_text(map_path, "\n".join(lines))
    return Path(csv_path), Path(map_path)


# topic -> (rate Hz or None for on-change, [(json path, canonical, unit, SI->unit factor)])
_MCAP_TOPICS: dict[str, tuple[float | None, list[tuple[str, str, str, float]]]] = {
    "/nav/state": (20.0, [
        ("twist.u", "u", "m/s", 1.0), ("twist.v", "v", "m/s", 1.0),
        ("twist.w", "w", "m/s", 1.0), ("twist.q", "q", "rad/s", 1.0),
        ("twist.r", "r", "rad/s", 1.0), ("pose.x", "x", "m", 1.0), ("pose.y", "y", "m", 1.0),
        ("pose.depth", "z", "m", 1.0), ("pose.pitch_deg", "theta", "deg", np.degrees(1.0)),
        ("pose.heading_deg", "psi", "deg", np.degrees(1.0)),
    ]),
    "/thrusters/rpm": (10.0, [(f"data[{i - 1}]", f"n_{i}", "rpm", 60.0) for i in _T]),
    "/thrusters/cmd": (10.0, [(f"thrust[{i - 1}]", f"T_pd_{i}", "N", 1.0) for i in _T]),
    "/thrusters/power": (10.0, [(f"voltage[{i - 1}]", f"V_{i}", "V", 1.0) for i in _T]
                         + [(f"current[{i - 1}]", f"I_{i}", "A", 1.0) for i in _T]),
    "/control/wrench": (10.0, [
        ("force.x", "X", "N", 1.0), ("force.z", "Z", "N", 1.0),
        ("torque.y", "M", "N*m", 1.0), ("torque.z", "N", "N*m", 1.0),
    ]),
    "/setpoint": (None, [
        ("speed", "u_d", "m/s", 1.0), ("heading_deg", "psi_d", "deg", np.degrees(1.0)),
        ("depth", "z_d", "m", 1.0), ("pitch_deg", "theta_d", "deg", np.degrees(1.0)),
    ]),
}


def _set(obj: dict, path: str, value: float | None) -> None:
    """Set ``a.b[2]`` in nested dicts/lists."""
    parts = path.split(".")
    for p in parts[:-1]:
        obj = obj.setdefault(p, {})
    last = parts[-1]
    if "[" in last:
        name, idx = last[:-1].split("[")
        arr = obj.setdefault(name, [])
        arr.extend([None] * (int(idx) + 1 - len(arr)))
        arr[int(idx)] = value
    else:
        obj[last] = value


def _json_schema(fields: list[tuple[str, str, str, float]]) -> dict:
    schema: dict = {"type": "object", "properties": {}}
    for path, canon, unit, _ in fields:
        node = schema
        parts = path.split(".")
        for p in parts[:-1]:
            node = node["properties"].setdefault(p, {"type": "object", "properties": {}})
        last = parts[-1].split("[")[0]
        if "[" in parts[-1]:
            node["properties"][last] = {"type": "array", "items": {"type": ["number", "null"]}}
        else:
            node["properties"][last] = {"type": ["number", "null"],
                                        "description": f"{canon} [{unit}]"}
    return schema


def write_multirate_mcap(frame: pd.DataFrame, path: str | Path, start_utc: str,
                         map_path: str | Path | None = None, seed: int = 0, *,
                         rates_hz: Mapping[str, float] | None = None, jitter_s: float = 2e-3,
                         drop_prob: float = 0.0) -> tuple[Path, Path]:
    """Write ``frame`` as a JSON MCAP with topics at different rates, plus its mapping.

    /nav/state 20 Hz, /thrusters/* and /control/wrench 10 Hz (arrays and nested objects;
    ``rates_hz`` overrides per topic), /setpoint on change. Each topic samples the latest
    frame row (sample and hold) with up to ``jitter_s`` of timestamp jitter; with
    ``drop_prob`` each periodic message after a topic's first is lost with that probability
    (sequence numbers stay contiguous, as recorders number what they write). The mapping
    goes to ``map_path`` (default ``<path>.map.toml`` beside the file). Returns
    ``(mcap_path, map_path)``.
    """
    rng = np.random.default_rng(seed)
    drop_rng = np.random.default_rng([seed, 1])
    path = Path(path)
    map_path = Path(map_path) if map_path else path.with_suffix(".map.toml")
    t = frame["t"].to_numpy(dtype=float)
    start_ns = parse_utc(start_utc)
    msgs: list[tuple[int, str, bytes]] = []
    topics = {}
    for topic, (rate, fields) in _MCAP_TOPICS.items():
        if rate is not None and rates_hz and topic in rates_hz:
            rate = rates_hz[topic]
        fields = [f for f in fields if f[1] in frame.columns]
        if not fields:
            continue
        topics[topic] = fields
        values = np.column_stack([
            _to_heading_deg(frame[c].to_numpy(float)) if c in _HEADINGS else
            frame[c].to_numpy(float) * k for _, c, _, k in fields])
        if rate is None:  # on change
            change = np.r_[True, np.any(np.diff(values, axis=0) != 0, axis=1)]
            rows, times = np.flatnonzero(change), t[change]
        else:
            times = np.arange(t[0], t[-1] + 1e-9, 1.0 / rate)
            rows = np.searchsorted(t, times + 1e-9, side="right") - 1
            times = times + rng.uniform(0, jitter_s, len(times))
            if drop_prob > 0:
                keep = drop_rng.random(len(times)) >= drop_prob
                keep[0] = True
                rows, times = rows[keep], times[keep]
        for row, tk in zip(rows, times, strict=True):
            msg: dict = {}
            for (p, _, _, _), v in zip(fields, values[row], strict=True):
                _set(msg, p, None if np.isnan(v) else round(float(v), 6))
            msgs.append((start_ns + round(tk * 1e9), topic, json.dumps(msg).encode()))
    msgs.sort(key=lambda m: m[0])
    with atomic_path(path) as tmp, tmp.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="auvlog synth_writers")
        ids = {}
        for topic, fields in topics.items():
            sid = w.register_schema(topic.strip("/").replace("/", "_"), "jsonschema",
                                    json.dumps(_json_schema(fields)).encode())
            ids[topic] = w.register_channel(topic, "json", sid)
        for seq, (ns, topic, data) in enumerate(msgs):
            w.add_message(ids[topic], log_time=ns, data=data, publish_time=ns, sequence=seq)
        w.finish()
    lines = ["# Mapping for the multi-rate JSON MCAP (written by auvlog.synth_writers).",
             "[resample]", "max_gap_s = 1.0", ""]
    for topic, fields in topics.items():
        for p, c, unit, _ in fields:
            lines += [f"[channels.{c}]", f"source = {_toml_str(f'{topic}:{p}')}",
                      f"unit = {_toml_str(unit)}"]
            if _MCAP_TOPICS[topic][0] is None:
                lines.append("max_gap_s = inf  # published on change: hold until the next")
            lines.append("")
    atomic_write_text(map_path, "\n".join(lines))
    return path, map_path


_TANK_MAPPING = """# Mapping for a tank (bollard) test CSV (written by auvlog.synth_writers).
[time]
column = "time_s"
format = "seconds"

[extra.thruster]
column = "thruster"
unit = "dimensionless"

[extra.n_meas]
column = "rpm"
unit = "rpm"
si_unit = "rev/s"

[extra.thrust_meas]
column = "thrust"
unit = "N"

[extra.V_meas]
column = "voltage_V"
unit = "V"

[extra.I_meas]
column = "current_A"
unit = "A"
"""


def write_tank_csv(frame_or_arrays: pd.DataFrame | Mapping[str, np.ndarray], path: str | Path,
                   map_path: str | Path | None = None) -> tuple[Path, Path]:
    """Write a bollard-test CSV: ``time_s, thruster, rpm, thrust, voltage_V, current_A``.

    Thrust is in N; ``auvlog.fit.tank.load_tank`` reads the file without a mapping.

    Input columns (SI): ``thruster`` (1..4), ``n`` (rev/s, signed), ``thrust`` (N), ``V``
    (V), ``I`` (A), optional ``t`` (s; default one point per second). Also writes the
    mapping (default ``<path>.map.toml``). Returns ``(csv_path, map_path)``.
    """
    df = pd.DataFrame(dict(frame_or_arrays))
    missing = [c for c in ("thruster", "n", "thrust", "V", "I") if c not in df]
    if missing:
        raise KeyError(f"tank data lacks {missing}")
    t = df["t"].to_numpy(float) if "t" in df else np.arange(len(df), dtype=float)
    out = pd.DataFrame({
        "time_s": np.round(t, 3),
        "thruster": df["thruster"].astype(int),
        "rpm": np.round(df["n"].to_numpy(float) * 60.0, 1),
        "thrust": np.round(df["thrust"].to_numpy(float), 3),
        "voltage_V": np.round(df["V"].to_numpy(float), 3),
        "current_A": np.round(df["I"].to_numpy(float), 3),
    })
    path = Path(path)
    map_path = Path(map_path) if map_path else path.with_suffix(".map.toml")
    with atomic_path(path) as tmp:
        out.to_csv(tmp, index=False)
    atomic_write_text(map_path, _TANK_MAPPING)
    return path, map_path
