"""Small generated worlds shared by the world and feature-store tests (generated once per session)."""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

from vnla_tools.world.make import make_world

_TMP = tempfile.TemporaryDirectory(prefix="vnla-world-tests-")


@functools.cache
def small_world(houses: int = 6, seed: int = 3, feature_dim: int = 256) -> Path:
    """A generated data root (cached for the test session; treat it as read-only)."""
    return make_world(
        Path(_TMP.name) / f"w{houses}_{seed}_{feature_dim}", houses=houses, seed=seed, feature_dim=feature_dim
    )
