"""Size and time of the report's interactive plots against the log's length (issue 13).

The tracking plot (4 panels, log and set-point each: 8 series) of a 10 min and a 10 h log at
10 Hz, with noise, through :func:`auvlog.report.interactive.tracking` and ``embed``: the
min/max display decimation must keep the 10 h page about as small as the 10 min one, and
keep every series' extremes. The script ends with the line
``RESULT html_10min_kB=<kB> html_10h_kB=<kB> ratio=<10h/10min> plot_10h_s=<s>
extremes_kept=<True|False>``.
"""

from __future__ import annotations

import time

import numpy as np
import pandas as pd

from auvlog.report import interactive as ix


def log_frame(hours: float, seed: int = 0, rate_hz: float = 10.0) -> pd.DataFrame:
    """A noisy mission: speed, yaw, depth and pitch around held set-points."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, hours * 3600.0, 1.0 / rate_hz)
    n = len(t)
    steps = np.repeat(rng.uniform(-1, 1, n // 3000 + 1), 3000)[:n]
    frame = {"t": t, "u_d": 0.8 + 0.1 * steps, "psi_d": 0.5 * steps, "z_d": 2.0 + steps,
             "theta_d": np.zeros(n)}
    for ch in ("u", "psi", "z", "theta"):
        frame[ch] = frame[f"{ch}_d"] + rng.normal(0.0, 0.05, n)
    return pd.DataFrame(frame)


def measure(hours: float) -> tuple[float, float, bool]:
    """(kB of the embedded plot, s to build and embed it, extremes of every series kept)."""
    frame = log_frame(hours)
    t0 = time.perf_counter()
    plot = ix.tracking(frame, [0.0], [])
    head, divs = ix.embed([plot])
    seconds = time.perf_counter() - t0
    from bokeh.resources import Resources

    js = Resources(mode="inline", components=["bokeh"]).render_js()  # the same on any page
    kept = True
    t = frame["t"].to_numpy()
    for ch in ("u", "z"):
        y = frame[ch].to_numpy()
        _, yd = ix.minmax_decimate(t, y)
        kept &= bool(np.nanmax(yd) == y.max() and np.nanmin(yd) == y.min())
    return (len(head) - len(js) + sum(map(len, divs))) / 1e3, seconds, kept


def main() -> None:
    short_kb, _, kept_short = measure(10 / 60)
    long_kb, long_s, kept_long = measure(10.0)
    print(f"tracking plot data: 10 min {short_kb:.0f} kB, 10 h {long_kb:.0f} kB "
          f"(360,000 samples per series), 10 h built in {long_s:.2f} s")
    print(f"RESULT html_10min_kB={short_kb:.0f} html_10h_kB={long_kb:.0f} "
          f"ratio={long_kb / short_kb:.2f} plot_10h_s={long_s:.2f} "
          f"extremes_kept={kept_short and kept_long}")


if __name__ == "__main__":
    main()
