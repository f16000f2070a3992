"""Fabricated ResNet feature TSVs in the real format (formats.md §6), for tests and the scale benchmark.

Row ``k`` holds 36 x ``dim`` float32 values drawn from ``default_rng([seed, k])`` (non-negative,
like post-ReLU ResNet features), so a test can recompute any row. At ``dim`` 2048 one row is
393,216 base64 characters: 10,800 rows make the real file's 4.25 GB.
"""

from __future__ import annotations

import binascii
import json
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

VIEWS = 36


def fixture_row(seed: int, k: int, dim: int = 2048) -> np.ndarray:
    """The [36, dim] float32 features of row ``k``."""
    return np.random.default_rng([seed, k]).random((VIEWS, dim), dtype=np.float32)


def write_feature_tsv(path: Path, keys: Iterable[tuple[str, str]], seed: int = 0, dim: int = 2048) -> int:
    """Write one TSV row per (scan, viewpoint) in ``keys``; returns the row count."""
    path.parent.mkdir(parents=True, exist_ok=True)
    count = 0
    with open(path, "wb") as handle:
        for k, (scan, vp) in enumerate(keys):
            blob = binascii.b2a_base64(fixture_row(seed, k, dim).astype("<f4").tobytes(), newline=False)
            handle.write(b"\t".join([scan.encode(), vp.encode(), b"640", b"480", b"60", blob]) + b"\n")
            count += 1
    return count


def graph_keys(connectivity_dir: Path, scans: Sequence[str]) -> list[tuple[str, str]]:
    """(scan, image_id) of every viewpoint of every scan's connectivity file, in file order."""
    out = []
    for scan in scans:
        items = json.loads((connectivity_dir / f"{scan}_connectivity.json").read_text())
        out.extend((scan, item["image_id"]) for item in items)
    return out
