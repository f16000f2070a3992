"""Shared fixtures: the real reference data beside the checkout (``../shared``)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
REAL_DATA = SHARED / "data"
GOLDEN = SHARED / "golden"


@pytest.fixture(scope="session")
def real_root() -> Path:
    """The real Matterport3D graphs and splits (``../shared/data``)."""
    if not (REAL_DATA / "connectivity").is_dir():
        pytest.skip("../shared/data is not beside the checkout")
    return REAL_DATA


@pytest.fixture(scope="session")
def golden_dir() -> Path:
    if not GOLDEN.is_dir():
        pytest.skip("../shared/golden is not beside the checkout")
    return GOLDEN
