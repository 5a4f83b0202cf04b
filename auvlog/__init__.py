"""auvlog: post-trial analysis of AUV field logs.

Ingest logs into one canonical table, replay the paper's TD and gain observers, identify
thruster constants, rerun the controllers in simulation and write a post-mission report.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("auvlog")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+local"

from auvlog.jit import configure_cache

configure_cache()  # before any kernel module imports numba: a read-only install still runs

__all__ = ["__version__"]
