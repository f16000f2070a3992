"""The original-code reference run (``../shared/golden/original_vnla``) laid out as a data root.

The fabricated feature TSV (478 MB) is written once by the reference's own ``make_features.py``
into a cache folder outside the repository, checked against its published SHA-256 and reused
by later test sessions (the folder name carries the hash).
"""

from __future__ import annotations

import fcntl
import gzip
import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

ORIGINAL_SCANS = (
    "qoiz87JEwZ2 sKLMLpTHeUy 82sE5b5pLXE PuKPg4mmafe Vvot9Ly1tCj 2n8kARJN3HM EDJbREhghzL 8WUmhLawc2A ULsKaCPVFJR VLzqgDo317F"
).split()
SPLITS = ("train", "val_seen", "val_unseen", "test_seen", "test_unseen")
CHECKPOINT = "main_learned_nav_sample_ask_teacher_val_seen.ckpt"


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def build_original_root(reference: Path, connectivity: Path, cache: Path) -> Path:
    """The reference's data root under ``cache`` (built on first use; the TSV checked by SHA-256).

    A lock file serialises concurrent test workers; the feature store's own cache is built too.
    """
    expected = (reference / "ResNet-152-imagenet.tsv.sha256").read_text().split()[0]
    root = cache / f"original_vnla_{expected[:16]}"
    cache.mkdir(parents=True, exist_ok=True)
    with open(cache / f"{root.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (root / "complete.json").exists():
            _build(reference, connectivity, root, expected)
    return root


def _build(reference: Path, connectivity: Path, root: Path, expected: str) -> None:
    from vnla_tools.io.dataroot import DataRoot
    from vnla_tools.io.features import open_feature_store

    done = root / "complete.json"
    if root.exists():
        shutil.rmtree(root)
    (root / "connectivity").mkdir(parents=True)
    for scan in ORIGINAL_SCANS:
        shutil.copy(connectivity / f"{scan}_connectivity.json", root / "connectivity")
        regions = root / "v1" / "scans" / scan / "house_segmentations"
        regions.mkdir(parents=True)
        shutil.copy(reference / "panorama_to_region" / f"{scan}.txt", regions / "panorama_to_region.txt")
    (root / "asknav").mkdir()
    for split in SPLITS:
        with gzip.open(reference / "asknav" / f"asknav_{split}.json.gz", "rb") as src:
            (root / "asknav" / f"asknav_{split}.json").write_bytes(src.read())
    for name in ("train_vocab.txt", "verbal_hard_vocab.txt"):
        shutil.copy(reference / "asknav" / name, root / "asknav")
    (root / "img_features").mkdir()
    tsv = root / "img_features" / "ResNet-152-imagenet.tsv"
    partial = tsv.with_suffix(".tsv.partial")
    subprocess.run(
        [
            sys.executable,
            str(reference / "make_features.py"),
            str(root / "connectivity"),
            str(partial),
            *ORIGINAL_SCANS,
        ],
        check=True,
        stdout=subprocess.DEVNULL,
    )
    actual = _sha256(partial)
    if actual != expected:
        raise RuntimeError(f"fabricated feature TSV has SHA-256 {actual}, expected {expected}")
    partial.rename(tsv)
    open_feature_store(DataRoot(root)).features(["8WUmhLawc2A"], [0], [0])  # converts the TSV once
    done.write_text(json.dumps({"sha256": expected}))
