"""The paths inside a data root (README "Data root"); finding the root is :mod:`vnla_tools.dataroot`."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from vnla_tools.errors import DataError

SPLITS = ("train", "val", "test")
TASK_SPLITS = ("train", "val_seen", "val_unseen", "test_seen", "test_unseen")


def default_cache_dir() -> Path:
    """Folder for generated data (the embedded default world): ``$VNLA_CACHE_DIR`` or ``~/.cache/vnla``."""
    env = os.environ.get("VNLA_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "vnla"


@dataclass(frozen=True)
class DataRoot:
    """A data root laid out like VNLA's ``PT_DATA_DIR`` plus Matterport's ``v1/scans``.

    ``features_cache`` / ``features_dtype``: where and how a real feature TSV is converted
    (``io/feature_tsv.py``; None = beside the TSV when writable, else the cache folder).
    """

    path: Path
    features_cache: Path | None = None
    features_dtype: str = "float32"

    @property
    def connectivity_dir(self) -> Path:
        return self.path / "connectivity"

    def connectivity_file(self, scan: str) -> Path:
        return self.connectivity_dir / f"{scan}_connectivity.json"

    def split_file(self, split: str) -> Path:
        return self.path / "splits" / f"scenes_{split}.txt"

    def house_file(self, scan: str) -> Path:
        return self.path / "v1" / "scans" / scan / "house_segmentations" / f"{scan}.house"

    def panorama_to_region_file(self, scan: str) -> Path:
        return self.path / "v1" / "scans" / scan / "house_segmentations" / "panorama_to_region.txt"

    def task_file(self, kind: str, split: str) -> Path:
        """Original task file, ``kind`` being ``asknav`` or ``noroom``."""
        return self.path / kind / f"{kind}_{split}.json"

    @property
    def features_dir(self) -> Path:
        return self.path / "img_features"

    @property
    def com_dir(self) -> Path:
        return self.path / "com"

    def mp_dir(self, task_type: str) -> Path:
        return self.path / "mp" / task_type

    def scans(self) -> list[str]:
        """Scans of this root: ``connectivity/scans.txt`` if present, else every connectivity file."""
        listing = self.connectivity_dir / "scans.txt"
        if listing.exists():
            return [s for s in listing.read_text().split() if s]
        if not self.connectivity_dir.is_dir():
            raise DataError("no connectivity folder in data root", path=self.connectivity_dir)
        return sorted(p.name[: -len("_connectivity.json")] for p in self.connectivity_dir.glob("*_connectivity.json"))

    def split_scans(self, split: str) -> list[str]:
        """Scans listed in ``splits/scenes_<split>.txt``."""
        if split not in SPLITS:
            raise DataError(f"unknown split '{split}' (expected one of {', '.join(SPLITS)})", field="split")
        path = self.split_file(split)
        if not path.exists():
            raise DataError("split file not found", path=path)
        return [s for s in path.read_text().split() if s]
