"""ns per phi(x, b) = |x|^b atan(x) (eq. 23): glibc ``pow`` + ``atan`` against auvlog.fastmath.

Both evaluate the TD observer's eight phi arguments of an RK4 stage as an 8-lane array (b =
0.1, the vehicle file's), ``ROUNDS`` times over arguments at the scale of the observers'
errors (1e-4 .. 10, both signs, a few zeros); the glibc loop is today's scalar ``_phi``,
``phi_lanes`` the branch-free loop LLVM vectorises. Medians of ``REPEATS`` runs in one
process, interleaved; also says whether the compiled ``phi_lanes`` loop uses ymm registers.
Ends with one RESULT line, with the 1-minute load average.
"""

from __future__ import annotations

import math
import os
import statistics
import sys
import time

import numpy as np
from numba import njit

from auvlog.fastmath import phi_lanes

LANES = 8
ROUNDS = 200_000
REPEATS = 7


@njit(cache=True, error_model="numpy")
def glibc_rounds(args, b, lane):
    """Sum of phi over ``args`` (rounds, 8) by glibc, one 8-lane array a round."""
    acc = 0.0
    for k in range(args.shape[0]):
        for i in range(LANES):
            x = args[k, i]
            lane[i] = abs(x) ** b[i] * math.atan(x) if x != 0.0 else 0.0
        for i in range(LANES):
            acc += lane[i]
    return acc


@njit(cache=True, error_model="numpy")
def fast_rounds(args, b, lane):
    """Sum of phi over ``args`` (rounds, 8) by :func:`phi_lanes`, one 8-lane array a round."""
    lanes = np.empty(2 * LANES)  # arguments, then exponents (as the TD observer's)
    for i in range(LANES):
        lanes[LANES + i] = b[i]
    acc = 0.0
    for k in range(args.shape[0]):
        for i in range(LANES):
            lanes[i] = args[k, i]
        phi_lanes(lanes)
        for i in range(LANES):
            acc += lanes[i]
    return acc


def uses_ymm() -> bool:
    """True if the compiled ``fast_rounds`` has packed AVX2 double arithmetic."""
    asm = next(iter(fast_rounds.inspect_asm().values()))
    return "ymm" in asm and ("vmulpd" in asm or "vfmadd" in asm)


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else ROUNDS
    rng = np.random.default_rng(3)
    args = rng.choice([-1.0, 1.0], (rounds, LANES)) * 10.0 ** rng.uniform(-4, 1, (rounds, LANES))
    args[rng.random((rounds, LANES)) < 0.01] = 0.0
    b = np.full(LANES, 0.1)
    lane = np.empty(LANES)
    a, f = glibc_rounds(args, b, lane), fast_rounds(args, b, lane)
    assert abs(a - f) <= 1e-12 * np.abs(args).sum(), (a, f)
    t_glibc, t_fast = [], []
    for _ in range(REPEATS):
        for fn, acc in ((glibc_rounds, t_glibc), (fast_rounds, t_fast)):
            t0 = time.perf_counter()
            fn(args, b, lane)
            acc.append(time.perf_counter() - t0)
    n = rounds * LANES
    g, v = statistics.median(t_glibc) * 1e9 / n, statistics.median(t_fast) * 1e9 / n
    load1 = os.getloadavg()[0]
    print(f"phi, {n:,} evaluations in 8-lane arrays: glibc pow + atan {g:.1f} ns, "
          f"fastmath.phi_lanes {v:.1f} ns ({g / v:.2f}x); ymm in the loop: {uses_ymm()}")
    print(f"RESULT glibc_ns_per_phi={g:.2f} fast_ns_per_phi={v:.2f} speedup={g / v:.2f} "
          f"vectorised={uses_ymm()} load1={load1:.2f}")


if __name__ == "__main__":
    main()
