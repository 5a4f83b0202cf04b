"""Figure of thrust-curve fits: data, fitted eq. (38) curve, and residuals, per thruster."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from auvlog.fit.thrust_curve import ThrustCurveFit


def plot_thrust_curve(fits: dict[int | str, ThrustCurveFit], *, title: str | None = None) -> Figure:
    """One column per thruster: thrust F (N) against shaft speed n (rev/s) with the chosen
    model (solid) and eq. (38) with one C_n (dashed) when they differ; residuals F - F_hat (N)
    below. Returns the Figure (no file I/O; the caller saves it)."""
    k = max(len(fits), 1)
    fig = Figure(figsize=(4.2 * k, 6.0), layout="constrained")
    axes = fig.subplots(2, k, squeeze=False, sharex="col", height_ratios=[3, 1.4])
    for j, (tid, fit) in enumerate(fits.items()):
        top, bottom = axes[0, j], axes[1, j]
        lo = min(float(np.min(fit.n)), 0.0)
        hi = max(float(np.max(fit.n)), 0.0)
        grid = np.linspace(lo, hi, 400)
        top.plot(fit.n, fit.F, ".", ms=3, color="0.35", label=f"data ({fit.n_points} pts)")
        label = fit.model
        if fit.asymmetric:
            label += f"\nC_fwd={fit.C_n_fwd:.4g}, C_rev={fit.C_n_rev:.4g}"
        else:
            label += f"\nC_n={fit.C_n:.4g}"
        if fit.dead_zone is not None:
            label += f", n0={fit.dead_zone:.3g} rev/s"
        top.plot(grid, fit.predict(grid), "-", color="C0", label=label)
        if fit.model != "symmetric":
            top.plot(
                grid,
                fit.C_n_eq38 * grid * np.abs(grid),
                "--",
                color="C3",
                lw=1,
                label=f"eq. 38, C_n={fit.C_n_eq38:.4g}",
            )
        top.set_title(f"thruster {tid}  (R$^2$={fit.r2:.5f})")
        top.set_ylabel("thrust F [N]")
        top.grid(alpha=0.3)
        top.legend(fontsize=7, loc="upper left")
        bottom.axhline(0.0, color="0.5", lw=0.8)
        bottom.plot(fit.n, fit.residuals, ".", ms=3, color="C0")
        bottom.set_xlabel("shaft speed n [rev/s]")
        bottom.set_ylabel("residual [N]")
        bottom.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    return fig
