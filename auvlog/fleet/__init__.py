"""Fleet scale: a catalogue of missions, batches on Dask, Monte Carlo campaigns, trends."""

from pathlib import Path

DEFAULT_CATALOG = Path("auvlog-catalog.duckdb")
"""The catalogue file when none is given (a DuckDB file in the working folder)."""
