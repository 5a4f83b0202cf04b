"""Tank (bollard) test files -> a frame ``thruster``, ``n`` (rev/s, signed), ``F`` (N) in SI.

:func:`load_tank` reads CSV or canonical Parquet with the columns and units given by
arguments or a mapping. The mapping is the log mapping `auvlog ingest` reads
(docs/mapping.md), so one file serves both commands; the tank roles are the extra channels
``thruster`` (id; absent: the whole file is one thruster), ``n_meas`` (shaft speed, any pint
frequency unit), ``thrust_meas`` (any force unit), ``V_meas`` (V), ``I_meas`` (A) and
``[time]``; options only a bollard table needs go in a ``[tank]`` section (``fit``
reads it, ``ingest`` refuses it)::

    [time]
    column = "time_s"         # optional: the file is then a time series of holds
    [extra.thruster]
    column = "motor"
    [extra.n_meas]
    column = "RPM"
    unit = "rpm"
    [extra.thrust_meas]
    column = "Force"
    unit = "kgf"
    [tank]
    sign_column = "PWM"       # speed is unsigned, direction from this column
    sign_neutral = 1500.0     #   above: forward (+), below: reverse (-)
    exclude_zeroed = true     # flag rows with speed = 0 and thrust = 0 (a zeroed band)

A flat mapping with the keys of :data:`MAPPING_KEYS` (the arguments' names) is still read.
Column names are matched after stripping surrounding white space. :func:`steady_holds`
reduces a time series (a rig that holds each command for some seconds and logs at a fixed
rate) to one steady thrust per hold. :func:`load_t200` reads
Blue Robotics' public T200 tables (one CSV per supply voltage, or a folder of them).
"""

from __future__ import annotations

import csv
import itertools
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from auvlog.errors import FitError, LogFormatError, MappingError
from auvlog.fit.estimation import tau_int
from auvlog.io import check_input, read_toml
from auvlog.table import read_table
from auvlog.units import registry, to_si

REV_PER_S = "revolution / second"

MAPPING_KEYS = (
    "id_col",
    "rpm_col",
    "thrust_col",
    "speed_unit",
    "thrust_unit",
    "sign_col",
    "sign_neutral",
    "exclude_zeroed",
    "time_col",
    "voltage_col",
    "current_col",
)
_ID_ALIASES = ("thruster", "thruster_id", "id")
_SPEED_ALIASES = ("n", "n_meas", "rpm", "speed")
_THRUST_ALIASES = ("F", "thrust_meas", "thrust", "force")
_TIME_ALIASES = ("t", "time", "time_s")
_VOLTAGE_ALIASES = ("V", "V_meas", "voltage", "voltage_V")
_CURRENT_ALIASES = ("I", "I_meas", "current", "current_A")

T200_MAPPING: dict[str, Any] = {
    "id_col": "Voltage (V)",
    "rpm_col": "RPM",
    "thrust_col": "Force (Kg f)",
    "speed_unit": "rpm",
    "thrust_unit": "kgf",
    "sign_col": "PWM (\u00b5s)",
    "sign_neutral": 1500.0,
    "exclude_zeroed": True,
}
"""Blue Robotics T200 tables (SOURCE.md): unsigned RPM, PWM > 1500 us forward, kgf, zeroed band."""


def load_mapping(path: str | Path) -> dict[str, Any]:
    """Read a tank mapping (a log mapping, or the flat keys of :data:`MAPPING_KEYS`) as the
    flat keys :func:`load_tank` takes."""
    path = Path(path)
    data, _ = read_toml(path, MappingError)
    if any(key in data for key in _LOG_SECTIONS):
        return _from_log_mapping(data, path)
    for key in data:
        if key not in MAPPING_KEYS:
            raise MappingError(
                f"unknown key (expected one of {', '.join(MAPPING_KEYS)})", path=path, field=key
            )
    for key in ("id_col", "rpm_col", "thrust_col", "speed_unit", "thrust_unit", "sign_col",
                "time_col", "voltage_col", "current_col"):
        if key in data and not isinstance(data[key], str):
            raise MappingError(f"expected a string, got {data[key]!r}", path=path, field=key)
    if "sign_neutral" in data and (
        isinstance(data["sign_neutral"], bool) or not isinstance(data["sign_neutral"], int | float)
    ):
        raise MappingError(
            f"expected a number, got {data['sign_neutral']!r}", path=path, field="sign_neutral"
        )
    if "exclude_zeroed" in data and not isinstance(data["exclude_zeroed"], bool):
        raise MappingError(
            f"expected true or false, got {data['exclude_zeroed']!r}",
            path=path,
            field="exclude_zeroed",
        )
    return data


_LOG_SECTIONS = ("csv", "time", "resample", "quality", "channels", "extra", "tank")
_TANK_ROLES = {"thruster": "id_col", "n_meas": "rpm_col", "thrust_meas": "thrust_col",
               "V_meas": "voltage_col", "I_meas": "current_col"}
_TANK_OPTIONS = {"sign_column": "sign_col", "sign_neutral": "sign_neutral",
                 "exclude_zeroed": "exclude_zeroed"}
_ROLE_UNITS = {"rpm_col": "speed_unit", "thrust_col": "thrust_unit"}
_FIXED_UNITS = {"voltage_col": "V", "current_col": "A"}


def _from_log_mapping(data: dict[str, Any], path: Path) -> dict[str, Any]:
    """The flat tank keys of a log mapping (the extra channels of :data:`_TANK_ROLES`)."""
    from auvlog.ingest.mapping import mapping_from_dict

    tank = data.pop("tank", {})
    if not isinstance(tank, dict):
        raise MappingError("expected a table", path=path, field="tank")
    mapping = mapping_from_dict(data, str(path))
    flat: dict[str, Any] = {}
    for key, value in tank.items():
        if key not in _TANK_OPTIONS:
            raise MappingError(f"unknown key (expected one of {', '.join(_TANK_OPTIONS)})",
                               path=path, field=f"tank.{key}")
        flat[_TANK_OPTIONS[key]] = value
    if mapping.time_column is not None:
        flat["time_col"] = mapping.time_column
    for ch in mapping.channels.values():
        role = _TANK_ROLES.get(ch.name)
        if role is None:
            continue
        if ch.column is None:
            raise MappingError("a tank channel needs a column", path=path, field=f"extra.{ch.name}")
        flat[role] = ch.column
        if role in _ROLE_UNITS and ch.unit_given:
            flat[_ROLE_UNITS[role]] = ch.unit
        if role in _FIXED_UNITS and ch.unit_given and ch.unit != _FIXED_UNITS[role]:
            raise MappingError(f"expected unit {_FIXED_UNITS[role]!r}, got {ch.unit!r}",
                               path=path, field=f"extra.{ch.name}.unit")
    if "rpm_col" not in flat or "thrust_col" not in flat:
        raise MappingError("a tank mapping needs [extra.n_meas] and [extra.thrust_meas]",
                           path=path, field="extra")
    return flat


def _read_raw(path: Path) -> tuple[pd.DataFrame, dict[str, str]]:
    """Frame with stripped column names, and units from Parquet metadata (if any)."""
    check_input(path, LogFormatError)  # a FIFO or a device would block or never end
    units: dict[str, str] = {}
    if path.suffix.lower() in (".parquet", ".pq"):
        frame, meta = read_table(path)
        units = {str(k).strip(): v for k, v in (meta.get("units") or {}).items()}
    else:
        with path.open("rb") as f:
            if f.read(4) == b"PK\x03\x04" and path.suffix.lower() in (".xlsx", ".xlsm", ".ods"):
                raise LogFormatError("a spreadsheet workbook is not read: export the sheet as "
                                     "CSV (or Parquet)", path=path)
        frame = None
        for enc in ("utf-8-sig", "latin-1"):
            try:
                frame = pd.read_csv(path, encoding=enc, sep=None, engine="python")
                break
            except UnicodeDecodeError:
                continue
            except (pd.errors.ParserError, pd.errors.EmptyDataError, csv.Error) as err:
                raise LogFormatError(f"not a readable CSV file ({err})", path=path) from None
        if frame is None:  # pragma: no cover - latin-1 decodes any byte string
            raise LogFormatError("cannot decode the file", path=path)
    frame.columns = [str(c).strip() for c in frame.columns]
    # trailing commas give empty "Unnamed: k" columns
    empty = [c for c in frame.columns if c.startswith("Unnamed:") and frame[c].isna().all()]
    frame = frame.drop(columns=empty)
    if len(frame) == 0:
        raise LogFormatError("no data rows", path=path)
    return frame, units


def _pick(
    frame: pd.DataFrame,
    given: str | None,
    aliases: tuple[str, ...],
    what: str,
    path: Path,
    *,
    required: bool = True,
) -> str | None:
    cols = list(frame.columns)
    if given is not None:
        name = given.strip()
        if name not in cols:
            raise MappingError(
                f"no such column (have {', '.join(cols)})", path=path, field=f"{what}={given!r}"
            )
        return name
    lower = {c.lower(): c for c in cols}
    for a in aliases:
        if a.lower() in lower:
            return lower[a.lower()]
    if not required:
        return None
    raise MappingError(
        f"no {what} column found (tried {', '.join(aliases)}; have {', '.join(cols)}): "
        f"name it with --{what.replace('_', '-')} or a mapping",
        path=path,
        field=what,
    )


def _numeric(frame: pd.DataFrame, col: str, path: Path) -> np.ndarray:
    values = pd.to_numeric(frame[col], errors="coerce")
    bad = values.isna() & frame[col].notna()
    if bad.any():
        first = frame[col][bad].iloc[0]
        raise LogFormatError(
            f"{int(bad.sum())} non-numeric value(s), first {first!r}", path=path, field=col
        )
    return values.to_numpy(dtype=float)


def speed_to_rev_s(
    values: np.ndarray, unit: str, *, path: str | None = None, field: str | None = None
) -> np.ndarray:
    """Shaft speed in ``unit`` -> rev/s. ``rev`` means revolution; a plain frequency (Hz, 1/s)
    counts revolutions per second (pint alone would read Hz as rad/s)."""
    unit = re.sub(r"\brev\b", "revolution", unit)
    values = to_si(values, unit, REV_PER_S, path=path, field=field)  # checks unit and dimension
    base = registry().get_base_units(registry().Unit(unit))[1]
    if "radian" not in str(base):
        values = values * (2.0 * np.pi)
    return values


def load_tank(
    path: str | Path,
    *,
    id_col: str | None = None,
    rpm_col: str | None = None,
    thrust_col: str | None = None,
    mapping: str | Path | dict[str, Any] | None = None,
    speed_unit: str | None = None,
    thrust_unit: str | None = None,
) -> pd.DataFrame:
    """Read a tank test: columns ``thruster``, ``n`` (rev/s, signed), ``F`` (N), ``excluded``,
    and where the file has them ``t`` (s), ``V`` (V), ``I`` (A).

    Arguments override the ``mapping`` (a TOML path or a dict, see the module docstring).
    Units default to the Parquet metadata, else rev/s for a speed column named ``n`` (the
    canonical name) and rpm for any other, and N for thrust. Without an id column the file is
    one thruster, named by the file stem. ``excluded`` flags zeroed rows when the mapping sets
    ``exclude_zeroed``; ``frame.attrs["excluded_reason"]`` says why.
    """
    path = Path(path)
    mp = load_mapping(mapping) if isinstance(mapping, str | Path) else dict(mapping or {})
    given = {
        "id_col": id_col,
        "rpm_col": rpm_col,
        "thrust_col": thrust_col,
        "speed_unit": speed_unit,
        "thrust_unit": thrust_unit,
    }
    mp.update({k: v for k, v in given.items() if v is not None})

    frame, file_units = _read_raw(path)
    c_id = _pick(frame, mp.get("id_col"), _ID_ALIASES, "id_col", path, required=False)
    c_n = _pick(frame, mp.get("rpm_col"), _SPEED_ALIASES, "rpm_col", path)
    c_F = _pick(frame, mp.get("thrust_col"), _THRUST_ALIASES, "thrust_col", path)
    assert c_n is not None and c_F is not None
    # default: the file's metadata, else rev/s for the canonical column name n, else rpm
    s_unit = mp.get("speed_unit") or file_units.get(c_n) or ("rev/s" if c_n == "n" else "rpm")
    f_unit = mp.get("thrust_unit") or file_units.get(c_F) or "N"
    n = speed_to_rev_s(_numeric(frame, c_n, path), s_unit, path=str(path), field=c_n)
    F = to_si(_numeric(frame, c_F, path), f_unit, "N", path=str(path), field=c_F)

    sign_col = mp.get("sign_col")
    if sign_col is not None:
        c_s = _pick(frame, sign_col, (), "sign_col", path)
        assert c_s is not None
        cmd = _numeric(frame, c_s, path)
        if np.any(n < 0):
            raise MappingError(
                "sign_col is set but the speed column has negative values (already signed?)",
                path=path,
                field=c_n,
            )
        n = np.sign(cmd - float(mp.get("sign_neutral", 0.0))) * n

    if c_id is None:
        ids: Any = np.full(len(frame), path.stem, dtype=object)
    else:
        ids = frame[c_id].to_numpy()
        if pd.isna(ids).any():
            raise LogFormatError("missing thruster id", path=path, field=c_id)
        if np.issubdtype(np.asarray(ids).dtype, np.floating) and np.all(ids == np.round(ids)):
            ids = ids.astype(int)

    out = pd.DataFrame({"thruster": ids, "n": n, "F": F})
    for key, aliases, name in (("time_col", _TIME_ALIASES, "t"),
                               ("voltage_col", _VOLTAGE_ALIASES, "V"),
                               ("current_col", _CURRENT_ALIASES, "I")):
        c = _pick(frame, mp.get(key), aliases, key, path, required=False)
        if c is not None:
            out[name] = _numeric(frame, c, path)
    out["excluded"] = False
    out.attrs["source"] = str(path)
    if mp.get("exclude_zeroed"):
        zeroed = (n == 0) & (F == 0)
        out["excluded"] = zeroed
        out.attrs["excluded_reason"] = (
            f"{int(zeroed.sum())} zeroed row(s) (speed = 0 and thrust = 0: the data's dead band)"
        )
    return out


def load_t200(path: str | Path) -> pd.DataFrame:
    """Blue Robotics T200 bollard CSV(s): a file, or a folder of ``T200-Thrusters-<V>V.csv``.

    RPM is unsigned, the direction is sign(PWM - 1500 us) (1100-1500 reverse, 1500-1900
    forward); force kgf -> N with pint; rows zeroed by the manufacturer (below 300 RPM) are
    flagged ``excluded`` and counted. The thruster id is the supply voltage, e.g. ``"16V"``.
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("T200-Thrusters-*V.csv"), key=_volts_of)
        if not files:
            raise LogFormatError("no T200-Thrusters-<V>V.csv files in this folder", path=path)
    else:
        files = [path]
    frames = []
    reasons = []
    for f in files:
        part = load_tank(f, mapping=T200_MAPPING)
        part["thruster"] = [
            f"{int(v)}V" if float(v).is_integer() else f"{v}V" for v in part["thruster"]
        ]
        frames.append(part)
        reasons.append(f"{f.name}: {part.attrs.get('excluded_reason', '0 zeroed rows')}")
    out = pd.concat(frames, ignore_index=True)
    out.attrs["source"] = str(path)
    out.attrs["sources"] = [str(f) for f in files]
    out.attrs["excluded_reason"] = "; ".join(reasons)
    return out


def _volts_of(p: Path) -> float:
    m = re.search(r"(\d+(?:\.\d+)?)V", p.stem)
    return float(m.group(1)) if m else float("inf")


# ----------------------------------------------------------------------------- holds
MIN_HOLD = 5
"""Fewest samples of a steady hold."""
TAU_GRID = np.geomspace(0.2, 40.0, 48)
"""Loss time constants [s] profiled for the transient of each hold."""
FINE = 41
"""Points of the fine profile over the coarse grid's interval."""


def _noise(x: np.ndarray) -> float:
    d = np.diff(x)
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0)) if d.size else 0.0


def _hold_runs(t: np.ndarray, n: np.ndarray) -> list[np.ndarray]:
    """Index runs where the shaft speed holds still: split at speed jumps (> 8 noise sd and
    0.5 % of the top speed) and time gaps; each run trimmed to the samples within 4 noise sd
    (+ 0.2 %) of its median."""
    sig = max(_noise(n), 1e-9)
    dt = np.diff(t)
    jump = (np.abs(np.diff(n)) > max(8.0 * sig, 0.005 * float(np.max(np.abs(n)))))
    jump |= dt > 5.0 * float(np.median(dt))
    cuts = [0, *list(np.flatnonzero(jump) + 1), t.size]
    runs = []
    for a, b in itertools.pairwise(cuts):
        idx = np.arange(a, b)
        if idx.size < MIN_HOLD:
            continue
        med = float(np.median(n[idx]))
        idx = idx[np.abs(n[idx] - med) <= 4.0 * sig + 0.002 * abs(med)]
        if idx.size >= MIN_HOLD and abs(med) > 8.0 * sig:
            runs.append(idx)
    return runs


def _hold_drive(n: np.ndarray, runs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """x = n|n| [rev^2/s^2] (eq. 38's drive) and the same with each hold's mean speed in the
    hold (``runs`` from :func:`_hold_runs`): the loss lag is driven by the latter, since the
    tachometer noise would enter x - L_tau x whole at small tau (errors in variables) and fit
    as a fast "loss"."""
    x = n * np.abs(n)
    xh = x.copy()
    for r in runs:
        m = float(np.mean(n[r]))
        xh[r] = m * abs(m)
    return x, xh


def _lowpass(t: np.ndarray, x: np.ndarray, tau: float) -> np.ndarray:
    """First-order lag of ``x`` with time constant ``tau`` [s] (eq. 39: the loss follows
    lam0 C_n n|n| so), exact for ``x`` linear between samples at each stretch's median
    step; restarted settled (lag = x) after a time gap."""
    from scipy.signal import lfilter

    out = np.empty_like(x)
    cuts = [0, *(np.flatnonzero(np.diff(t) > 5.0 * float(np.median(np.diff(t)))) + 1), x.size]
    for lo, hi in itertools.pairwise(cuts):
        xs = x[lo:hi]
        dt = float(np.median(np.diff(t[lo:hi]))) if hi - lo > 1 else 1.0
        a = math.exp(-dt / tau)
        b = (1.0 - a) * tau / dt  # y_k = a y_k-1 + (1 - b) x_k + (b - a) x_k-1
        out[lo:hi] = lfilter([1.0 - b, b - a], [1.0, -a], xs, zi=[b * xs[0]])[0]
    return out


def _transient_fit(F: np.ndarray, x: np.ndarray, z: np.ndarray, owner: np.ndarray,
                   sig: np.ndarray) -> tuple[float, float, np.ndarray, float]:
    """The loss transient's amplitude beta [N per (rev/s)^2] in F = c_+- x + beta z over
    every row (c_+- per direction; a row weighted by 1 / sig of its hold, ``owner``): beta,
    its (unscaled) variance, the residuals and the weighted residual sum of squares."""
    fwd = x > 0
    X = np.column_stack([x * fwd, x * ~fwd, z])
    X = X[:, np.any(X != 0, axis=0)]
    w = 1.0 / sig[owner]
    coef, *_ = np.linalg.lstsq(X * w[:, None], F * w, rcond=None)
    res = F - X @ coef
    var = float(np.linalg.pinv((X * w[:, None]).T @ (X * w[:, None]))[-1, -1])
    return float(coef[-1]), var, res, float(np.sum((res * w) ** 2))


def _owners(t: np.ndarray, runs: list[np.ndarray]) -> np.ndarray:
    """Per row, the hold it belongs to or leads into (a row between holds: the next one;
    after the last: the last)."""
    ends = np.array([t[r[-1]] for r in runs])
    return np.minimum(np.searchsorted(ends, t, side="left"), len(runs) - 1)


def steady_holds(data: pd.DataFrame, *, source: str | None = None) -> pd.DataFrame:
    """Reduce a tank time series (``thruster``, ``t`` [s], ``n`` [rev/s], ``F`` [N]) to one
    row per steady hold: ``n`` (the hold's mean), ``F`` (the steady thrust, N), ``F_sd`` (its
    independent error, N) and ``F_sys_beta``, ``F_sys_tau`` (N: the 1-sd shifts of every
    hold's F together, from the thruster's shared beta and tau).

    The loss settles with a time constant (eq. 39 at u = 0, 2-6 s on the harness rig) that a
    5-15 s hold may not outlast. With x = n|n| from the logged speed and L_tau x its
    first-order lag (:func:`_lowpass`, over the whole series: a hold starts from the previous
    one's loss; the series, and each stretch after a time gap, starts settled), eqs.
    (38), (39) give F = C_n x - lam0 C_n L_tau x = c x + beta (x - L_tau x)
    with c = (1 - lam0) C_n the bollard constant and beta = lam0 C_n. beta and tau (profiled
    on a grid) come from that fit over every row of the thruster, the steps between holds
    too (c per direction; a row weighted by the noise of its hold or the hold it leads into:
    the first second of a transient, where the speed loop settles, holds most of what the
    series knows about tau, 2-3.5x smaller sd of ln tau than the holds alone); each hold's
    steady thrust is then its mean of
    F - beta (x - L_tau x), which assumes no curve shape. ``F_sd`` is the statistical error
    of that mean (inflated by the autocorrelation time: an effective sample size). beta and
    tau are shared by the holds, so their errors move every hold at once and do not
    average out over holds: ``F_sys_beta`` = sd(beta) mean(z_h), ``F_sys_tau`` = the change
    of each hold's F across the tau interval (profile likelihood, 95 %, at least one grid
    step either side) over 2 x 1.96; both variances are scaled by chi^2 / dof and the
    residuals' autocorrelation time. tau is profiled on :data:`TAU_GRID`, then on a fine grid
    over that interval (the coarse grid's steps would cut the interval inside).
    ``attrs["holds"]``: per thruster (holds, unsettled holds: shorter than 3 tau; None when
    tau's interval reaches an end of the grid, so that the count would mean nothing);
    ``attrs["loss"]``: per thruster (beta [N/(rev/s)^2], tau [s], tau's 95 % interval [s];
    an end at the grid's 0.2 or 40 s: the transient does not bound tau there).
    """
    keep = np.isfinite(pd.to_numeric(data["t"], errors="coerce").to_numpy(dtype=float))
    if "excluded" in data.columns:
        keep &= ~data["excluded"].fillna(False).to_numpy(dtype=bool)
    rows = []
    holds: dict[Any, tuple[int, int | None]] = {}
    loss: dict[Any, tuple[float, float]] = {}
    for tid in pd.unique(data["thruster"]):
        d = data[(data["thruster"] == tid).to_numpy() & keep].sort_values("t")
        t, n, F = (d[c].to_numpy(dtype=float) for c in ("t", "n", "F"))
        ok = np.isfinite(n) & np.isfinite(F)
        t, n, F = t[ok], n[ok], F[ok]
        runs = _hold_runs(t, n) if t.size > MIN_HOLD else []
        if len(runs) < 3:
            raise FitError(f"{len(runs)} steady holds found in the time series; need >= 3 "
                           "(holds of >= 5 samples at a constant speed)", path=source,
                           field=f"thruster {tid}")
        x, xh = _hold_drive(n, runs)
        zs = [xh - _lowpass(t, xh, float(tau)) for tau in TAU_GRID]
        owner = _owners(t, runs)
        sig = np.array([max(float(np.std(F[r])), 1e-9) for r in runs])
        for _ in range(2):
            fits = [_transient_fit(F, x, z, owner, sig) for z in zs]
            prof = np.array([f[3] for f in fits])
            best = int(np.argmin(prof))
            beta, var_beta, res, _ = fits[best]
            sig = np.array([max(math.sqrt(float(res[r] @ res[r]) / max(r.size - 1, 1)), 1e-9)
                            for r in runs])
        dof = t.size - 3
        # chi^2 / dof (>= 1) times the autocorrelation time of the weighted residuals
        scale = max(prof[best] / max(dof, 1), 1.0) * tau_int(res / sig[owner])
        inside = np.flatnonzero(prof <= prof[best] + 3.84 * scale)
        # the coarse grid's 12 % steps cut the interval inside by up to a step each side:
        # the profile again on a fine grid over the coarse interval's neighbours
        taus = np.geomspace(TAU_GRID[max(inside[0] - 1, 0)],
                            TAU_GRID[min(inside[-1] + 1, TAU_GRID.size - 1)], FINE)
        zs = [xh - _lowpass(t, xh, float(tau)) for tau in taus]
        fits = [_transient_fit(F, x, z, owner, sig) for z in zs]
        prof = np.array([f[3] for f in fits])
        best = int(np.argmin(prof))
        beta, var_beta, res, _ = fits[best]
        tau = float(taus[best])
        inside = np.flatnonzero(prof <= prof[best] + 3.84 * scale)
        lo, hi = max(inside[0] - 1, 0), min(inside[-1] + 1, FINE - 1)
        F_ends = [np.array([float(np.mean(F[r] - fits[k][0] * zs[k][r])) for r in runs])
                  for k in (lo, hi)]
        F_tau = (F_ends[1] - F_ends[0]) / (2.0 * 1.959964)
        sd_beta = math.sqrt(var_beta * scale)
        z = zs[best]
        unsettled = 0
        # with tau's interval at an end of the grid the transient does not bound tau, and
        # "shorter than 3 tau" says nothing
        tau_bounded = taus[lo] > TAU_GRID[0] and taus[hi] < TAU_GRID[-1]
        for h, r in enumerate(runs):
            Fh = F[r] - beta * z[r]
            rows.append({"thruster": tid, "n": float(np.mean(n[r])), "F": float(np.mean(Fh)),
                         "F_sd": math.sqrt(float(np.var(Fh)) / r.size
                                           * tau_int(Fh - Fh.mean())),
                         "F_sys_beta": sd_beta * float(np.mean(z[r])),
                         "F_sys_tau": float(F_tau[h]),
                         "settled": bool(t[r][-1] - t[r][0] > 3.0 * tau)})
            unsettled += not rows[-1]["settled"]
        holds[tid] = (len(runs), unsettled if tau_bounded else None)
        loss[tid] = (beta, tau, float(taus[lo]), float(taus[hi]))
    out = pd.DataFrame(rows)
    out.attrs["holds"] = holds
    out.attrs["loss"] = loss
    out.attrs["source"] = data.attrs.get("source", source)
    return out
