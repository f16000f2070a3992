"""``build_com``: houses -> (matrix, labels, counts); ``build_com_files``: data root -> output files."""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vnla_tools import __version__
from vnla_tools.com.figures import Crop, parse_crop
from vnla_tools.com.houses import houses_incidence, read_houses, split_house_scans
from vnla_tools.com.outputs import ComPaths, write_com_outputs
from vnla_tools.com.variants import ComOptions, check_variant, com_from_incidence, effective_norm
from vnla_tools.com.wordvectors import load_glove, package_glove_files
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.house import House
from vnla_tools.io.labels import OBJECTS_FILE, REGION_LABELS_FILE
from vnla_tools.io.outputs import check_output_file

if TYPE_CHECKING:
    from gensim.models import KeyedVectors

VARIANT_TITLES = {
    "com": "COM: object co-occurrence",
    "ro": "COM-RO: objects and rooms",
    "ws": "COM-WS: GloVe word similarity",
}
NORM_TITLES = {"pmi": "PMI + logistic", "row": "row-wise", "none": "raw cosine"}
VALUE_LABELS = {
    "pmi": "logistic(PMI), 0 to 1",
    "row": "C_ij / off-diagonal row sum (diagonal 1)",
    "none": "cosine similarity",
}


def build_com(
    houses: Sequence[House],
    variant: str = "com",
    norm: str = "pmi",
    vectors: KeyedVectors | None = None,
    **options: Any,
) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Build one COM variant (docs/reference/com.md) from parsed houses.

    Returns ``(matrix, labels, counts)``: the normalised float64 N x N matrix, the N item names in
    index order and the counts before normalisation (int64; raw cosine similarities for ``ws``,
    whose ``houses`` are not used). ``options`` are the fields of :class:`ComOptions`
    (``zero_negative_pmi``, ``region_minus_one``, ``ro_count``, ``ws_normalisation``, ``ws_rooms``);
    ``vectors`` are the word vectors for ``ws`` (default: the installed GloVe 6B 50d).
    """
    settings = ComOptions(**options)
    check_variant(variant, norm)
    incidence = houses_incidence([] if variant == "ws" else houses, settings.region_minus_one)
    return com_from_incidence(incidence, variant, norm, settings, vectors)


def default_prefix(
    root: DataRoot, variant: str, norm: str, options: ComOptions = ComOptions(), split: str = "train"
) -> Path:
    """``<root>/com/<variant>_<norm>``, with norm ``raw`` for un-normalised COM-WS and a ``_<split>``
    suffix for houses other than the training split's (``com_pmi_all`` for ``--split all``)."""
    applied = effective_norm(variant, norm, options)
    suffix = "" if split == "train" or variant == "ws" else f"_{split}"
    return root.com_dir / f"{variant}_{'raw' if applied == 'none' else applied}{suffix}"


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


@dataclass(frozen=True)
class ComBuild:
    """What ``build_com_files`` wrote."""

    paths: ComPaths
    variant: str
    norm: str
    shape: tuple[int, int]
    scans: tuple[str, ...]


def build_com_files(
    root: DataRoot,
    variant: str = "com",
    norm: str = "pmi",
    split: str = "train",
    out: str | Path | None = None,
    glove: str | Path | None = None,
    crop: str | None = None,
    progress: Callable[[Iterable[str]], Iterable[str]] = iter,
    **options: Any,
) -> ComBuild:
    """Read the split's houses (not for ``ws``), build the variant and write the six output files.

    ``glove`` is a GloVe text file for ``ws`` (default: the installed package); ``crop`` is the
    heatmap zoom ``i0:i1,j0:j1``; ``progress`` wraps the scan iteration (e.g. ``tqdm``).
    """
    settings = ComOptions(**options)
    check_variant(variant, norm)
    applied = effective_norm(variant, norm, settings)
    prefix = Path(out) if out is not None else default_prefix(root, variant, norm, settings, split)
    check_output_file(prefix, what="COM output prefix")
    inputs: dict[str, Any] = {
        "objects.tsv": sha256_file(OBJECTS_FILE),
        "region_labels.tsv": sha256_file(REGION_LABELS_FILE),
    }
    scans: list[str] = []
    vectors = None
    if variant == "ws":
        vectors = load_glove(glove)
        glove_files = [Path(glove)] if glove is not None else list(package_glove_files())
        inputs["glove"] = {str(p): sha256_file(p) for p in glove_files}
        houses: list[House] = []
    else:
        scans = split_house_scans(root, split)
        read = read_houses(root, list(progress(scans)))
        inputs["houses"] = {scan: sha256_file(path) for scan, (path, _) in zip(scans, read)}
        houses = [house for _, house in read]
    matrix, labels, counts = build_com(houses, variant, norm, vectors=vectors, **settings.as_dict())
    window: Crop | None = parse_crop(crop, matrix.shape) if crop else None
    manifest = {
        "tool": "vnla build-com",
        "version": __version__,
        "variant": variant,
        "norm": applied,
        "options": settings.as_dict(),
        "split": None if variant == "ws" else split,
        "houses": scans,
        "data_root": str(root.path),
        "shape": list(matrix.shape),
        "crop": crop,
        "inputs": inputs,
        "outputs": {p.name[len(prefix.name) :]: p.name for p in ComPaths(prefix).all()},
    }
    title = f"{VARIANT_TITLES[variant]} ({NORM_TITLES[applied]})"
    paths = write_com_outputs(
        prefix, matrix, labels, counts, manifest, crop=window, title=title, value_label=VALUE_LABELS[applied]
    )
    return ComBuild(paths, variant, applied, tuple(matrix.shape), tuple(scans))
