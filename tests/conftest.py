"""Shared test fixtures and paths."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
SCENARIOS = REPO / "scenarios"


@pytest.fixture(scope="session")
def vehicle():
    from auvlog.vehicle import load_vehicle

    return load_vehicle()
