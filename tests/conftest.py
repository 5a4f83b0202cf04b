"""Shared test fixtures and paths; ``needs``/``require`` for optional data and tools."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SCENARIOS = REPO / "scenarios"
CI = os.environ.get("CI", "").lower() == "true"
"""In CI a test whose data or tool is missing fails instead of skipping."""


def require(available: bool, what: str) -> None:
    """Skip the running test if ``what`` (shared data, a browser) is missing; fail under CI."""
    if available:
        return
    if CI:
        pytest.fail(f"{what} missing (required in CI: CI=true)", pytrace=False)
    pytest.skip(f"{what} missing")


def needs(available: bool, what: str) -> pytest.MarkDecorator:
    """Mark form of :func:`require`: ``@needs(T200.is_dir(), "shared T200 data")``."""
    return pytest.mark.needs(available, what)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "needs(available, what): skip without it; fail in CI")


def pytest_runtest_setup(item: pytest.Item) -> None:
    for mark in item.iter_markers("needs"):
        require(*mark.args)


@pytest.fixture(scope="session")
def vehicle():
    from auvlog.vehicle import load_vehicle

    return load_vehicle()


def stderr_lines(text: str) -> list[str]:
    """The lines a command printed on stderr, less the one-off "compiling numba kernels"
    notice a cold cache adds (it is information, not an error line)."""
    from auvlog_cli.app import COMPILING

    return [ln for ln in text.strip().splitlines() if ln != COMPILING]
