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


@pytest.fixture(scope="session")
def original_reference(golden_dir: Path) -> Path:
    """The original VNLA code's reference run (``../shared/golden/original_vnla``)."""
    from original_helpers import CHECKPOINT

    folder = golden_dir / "original_vnla"
    if not (folder / CHECKPOINT).exists():
        pytest.skip("the original VNLA reference run is not in ../shared/golden")
    return folder


@pytest.fixture(scope="session")
def original_root(request, original_reference: Path, real_root: Path):
    """Its data root, built once into the pytest cache (the 478 MB feature TSV is written there, never here)."""
    from original_helpers import build_original_root

    from vnla_tools.io.dataroot import DataRoot

    cache = Path(request.config.cache.mkdir("original_vnla"))
    return DataRoot(build_original_root(original_reference, real_root / "connectivity", cache))


@pytest.fixture(scope="session")
def original_run(tmp_path_factory, original_reference: Path, original_root) -> Path:
    """The reference checkpoint imported into a run folder."""
    from original_helpers import CHECKPOINT

    from vnla_tools.agent.original_checkpoint import import_checkpoint

    out = tmp_path_factory.mktemp("imported") / "run"
    import_checkpoint(original_reference / CHECKPOINT, out, root=original_root)
    return out
