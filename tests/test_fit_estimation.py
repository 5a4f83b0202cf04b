"""The MAP solver's bookkeeping (auvlog.fit.estimation): no point evaluated twice, and
map_point is solve without the covariance."""

from __future__ import annotations

import numpy as np

from auvlog.fit.estimation import Param, map_point, solve


def _problem():
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 10.0, 300)
    y = 2.0 * np.exp(-t / 3.0) + 0.5 * np.sin(t) + 0.05 * rng.normal(size=t.size)
    calls: list[bytes] = []

    def data(th: np.ndarray) -> np.ndarray:
        calls.append(np.asarray(th, dtype=float).tobytes())
        return (y - th[0] * np.exp(-t / th[1]) - th[2] * np.sin(t)) / 0.05

    params = [Param("a", 1.5, 0.5), Param("T", 2.0, 0.5, True, 0.1, 50.0),
              Param("b", 0.0, 1.0, False, -5.0, 5.0)]
    return data, params, calls


def test_solve_evaluates_no_point_twice():
    data, params, calls = _problem()
    est = solve(data, params, max_nfev=40)
    assert len(calls) == len(set(calls))
    assert np.all(np.abs(est.values - [2.0, 3.0, 0.5]) < 4.0 * np.sqrt(np.diag(est.cov_z))
                  * np.abs([2.0, 3.0, 1.0]))


def test_map_point_is_solve_without_the_covariance():
    data, params, calls = _problem()
    values = map_point(data, params, max_nfev=40)
    n_point = len(calls)
    est = solve(data, params, max_nfev=40)
    assert np.array_equal(values, est.values)
    assert len(calls) - n_point == n_point + 2 * len(params)  # the central differences
