"""Thruster trends across missions and change detection.

Per thruster, the catalogue's fitted C_n, K_1, tau (``batch fit``, 95 % intervals) and the
smoothed loss per unit thrust (``batch replay``) are ordered by mission start. Each series
is tested for one change in its mean with a permutation test of the maximal two-sample
statistic

.. math::  T = \\max_{m \\le k \\le n-m} \\sqrt{k (n-k) / n}\\,
           |\\bar x_{1..k} - \\bar x_{k+1..n}|

(``m`` = :data:`MIN_SEGMENT` missions on each side). Its p-value is the share of random
orderings of the same values with a T at least as large, so under no change (values
exchangeable across missions) a series is flagged with probability at most its level.
With ``alpha`` for the vehicle, each of its ``N`` series is tested at ``alpha / N``
(Bonferroni): the chance that a vehicle with no change gets any flag is at most ``alpha``.
The change starts at the mission after the maximising ``k``. A change is *degrading* when
C_n falls, or K_1 or the loss per unit thrust rises (a fouled or damaged propeller).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from auvlog.fleet.catalog import Catalog
from auvlog.fleet.errors import CatalogError

QUANTITIES = ("C_n", "K_1", "tau", "loss_per_thrust")
DEGRADING = {"C_n": -1.0, "K_1": 1.0, "loss_per_thrust": 1.0}
"""Quantity -> sign of the shift that means a degrading thruster."""
MIN_SEGMENT = 2
N_PERMUTATIONS = 1999


@dataclass(frozen=True)
class ChangeTest:
    """One change test: the first mission after the change (``start``, 0-based position in
    the series), the p-value and the shift of the mean (after - before)."""

    start: int
    p_value: float
    shift: float
    statistic: float


def _statistic(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``x`` (..., n): max over k of the scaled mean difference, and the argmax k."""
    n = x.shape[-1]
    k = np.arange(MIN_SEGMENT, n - MIN_SEGMENT + 1)
    c = np.cumsum(x, axis=-1)[..., k - 1]
    total = np.sum(x, axis=-1, keepdims=True)
    diff = c / k - (total - c) / (n - k)
    t = np.sqrt(k * (n - k) / n) * np.abs(diff)
    j = np.argmax(t, axis=-1)
    return np.take_along_axis(t, j[..., None], axis=-1)[..., 0], k[j]


def detect_change(x: np.ndarray, *, n_permutations: int = N_PERMUTATIONS,
                  seed: int = 0) -> ChangeTest | None:
    """Permutation test for one change in the mean of ``x`` (module docstring); None when
    the series is shorter than ``2 * MIN_SEGMENT + 1``."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 2 * MIN_SEGMENT + 1:
        return None
    t_obs, k = _statistic(x)
    rng = np.random.default_rng(seed)
    perms = rng.permuted(np.broadcast_to(x, (n_permutations, n)), axis=1)
    t_perm, _ = _statistic(perms)
    p = (1.0 + np.count_nonzero(t_perm >= t_obs * (1.0 - 1e-12))) / (n_permutations + 1.0)
    shift = float(x[k:].mean() - x[:k].mean())
    return ChangeTest(start=int(k), p_value=float(p), shift=shift, statistic=float(t_obs))


@dataclass
class TrendResult:
    """``series``: one row per (mission, thruster, quantity) with ``index`` (mission order),
    value and 95 % interval; ``changes``: one row per tested series."""

    vehicle: str
    series: pd.DataFrame
    changes: pd.DataFrame
    alpha: float

    @property
    def note(self) -> str:
        n = len(self.changes)
        missions = self.series["mission_id"].nunique()
        if not n:
            return (f"{missions} missions: too few for a change test (at least "
                    f"{2 * MIN_SEGMENT + 1} fitted missions per series)")
        return (f"{missions} missions; one-change permutation test "
                f"per series at alpha {self.alpha:g} for the vehicle (Bonferroni over {n} "
                f"series: {self.alpha / max(n, 1):.3g} each); held (unidentified) fits left out")

    @property
    def degrading(self) -> pd.DataFrame:
        """Flagged degrading changes: thruster, quantity, the mission where it started."""
        return self.changes[self.changes["degrading"]].reset_index(drop=True)


def thruster_trends(catalog: Catalog, vehicle: str, *, alpha: float = 0.01,
                    quantities: tuple[str, ...] = QUANTITIES) -> TrendResult:
    """Trends of ``quantities`` per thruster over the missions of ``vehicle`` and one
    change test per series (module docstring)."""
    if not 0 < alpha < 1:
        raise CatalogError("must be in (0, 1)", field="--alpha")
    est = catalog.estimates(vehicle)
    if est.empty:
        known = ", ".join(catalog.vehicles()) or "none"
        raise CatalogError(f"no fitted or replayed missions of vehicle {vehicle!r} (vehicles "
                           f"in the catalogue: {known})", path=catalog.path, field="--vehicle")
    est = est[est["quantity"].isin(quantities) & (est["thruster"] > 0)]
    order = est[["mission_id"]].drop_duplicates().reset_index(drop=True)
    order["index"] = np.arange(len(order))
    series = est.merge(order, on="mission_id")
    tested = series[~series["held"]]
    groups = list(tested.groupby(["thruster", "quantity"], sort=True))
    rows = []
    for (th, q), g in groups:
        g = g.sort_values("index")
        test = detect_change(g["value"].to_numpy(dtype=float), seed=int(th))
        if test is None:
            continue
        start = g.iloc[test.start]
        flagged = test.p_value < alpha / max(len(groups), 1)
        rows.append({"thruster": int(th), "quantity": q, "missions": len(g),
                     "start_index": int(start["index"]), "start_mission": start["name"],
                     "shift": test.shift, "p_value": test.p_value, "flagged": bool(flagged),
                     "degrading": bool(flagged and np.sign(test.shift) == DEGRADING.get(q, 0))})
    changes = pd.DataFrame(rows, columns=["thruster", "quantity", "missions", "start_index",
                                          "start_mission", "shift", "p_value", "flagged",
                                          "degrading"])
    return TrendResult(vehicle=vehicle, series=series, changes=changes, alpha=alpha)


def write_trend_page(result: TrendResult, out: str) -> None:
    """The trend figures and the change table as one self-contained HTML page."""
    from auvlog.fleet.pages import trend_page

    trend_page(result.vehicle, result.series, result.changes, result.note, out)
