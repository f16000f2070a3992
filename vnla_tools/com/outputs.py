"""COM output files for one prefix, written together atomically, and loading them back."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from vnla_tools.com.figures import Crop, plot_com_heatmap
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import atomic_outputs, dumps_json
from vnla_tools.io.labels import accepted_objects, com_room_words

SUFFIXES = (".npy", ".labels.txt", ".pt", ".parquet", ".manifest.json", ".png")


@dataclass(frozen=True)
class ComPaths:
    """The six files of one COM prefix."""

    prefix: Path

    def _with(self, suffix: str) -> Path:
        return Path(str(self.prefix) + suffix)

    @property
    def npy(self) -> Path:
        return self._with(".npy")

    @property
    def labels(self) -> Path:
        return self._with(".labels.txt")

    @property
    def pt(self) -> Path:
        return self._with(".pt")

    @property
    def parquet(self) -> Path:
        return self._with(".parquet")

    @property
    def manifest(self) -> Path:
        return self._with(".manifest.json")

    @property
    def png(self) -> Path:
        return self._with(".png")

    def all(self) -> list[Path]:
        return [self._with(s) for s in SUFFIXES]


def tidy_table(matrix: np.ndarray, labels: Sequence[str], counts: np.ndarray) -> pd.DataFrame:
    """One row per matrix entry: indices, labels, count (int64 for counts, float64 for similarities), value."""
    n = len(labels)
    rows, cols = np.divmod(np.arange(n * n, dtype=np.int64), n)
    names = np.asarray(labels, dtype=object)
    count_values = counts.reshape(-1)
    if not np.issubdtype(count_values.dtype, np.integer):
        count_values = count_values.astype(np.float64)
    return pd.DataFrame(
        {
            "row_index": rows,
            "column_index": cols,
            "row_label": names[rows],
            "column_label": names[cols],
            "count": count_values,
            "value": matrix.reshape(-1).astype(np.float64),
        }
    )


def write_com_outputs(
    prefix: str | Path,
    matrix: np.ndarray,
    labels: Sequence[str],
    counts: np.ndarray,
    manifest: dict[str, Any],
    crop: Crop | None = None,
    title: str = "Object co-occurrence matrix",
    value_label: str = "matrix value",
) -> ComPaths:
    """Write ``PREFIX.{npy,labels.txt,pt,parquet,manifest.json,png}``: all of them or, on any error, none."""
    paths = ComPaths(Path(prefix))
    with atomic_outputs(paths.all()) as (npy, txt, pt, parquet, manifest_tmp, png):
        with npy.open("wb") as handle:
            np.save(handle, np.asarray(matrix, dtype=np.float64))
        txt.write_text("".join(f"{label}\n" for label in labels), encoding="utf-8")
        with pt.open("wb") as handle:
            torch.save(torch.from_numpy(np.asarray(matrix, dtype=np.float32)), handle)
        tidy_table(matrix, labels, counts).to_parquet(parquet, index=False)
        manifest_tmp.write_text(dumps_json(manifest), encoding="utf-8")
        plot_com_heatmap(matrix, labels, png, crop=crop, title=title, value_label=value_label)
    return paths


def _default_labels(size: int, path: Path) -> list[str]:
    objects = accepted_objects()
    if size == len(objects):
        return objects
    if size == len(objects) + len(com_room_words()):
        return objects + com_room_words()
    raise DataError(f"no labels file beside the matrix and its size {size} is neither 289 nor 320", path=path)


def load_com(prefix_or_pt: str | Path) -> tuple[torch.Tensor, list[str]]:
    """The float32 COM tensor and its labels, from ``PREFIX`` or a ``.pt`` file.

    Labels come from ``PREFIX.labels.txt``; a bare ``.pt`` (e.g. the original ``matrix.pt``) gets the
    289 object labels, or objects + 31 room words for a 320x320 matrix.
    """
    given = Path(prefix_or_pt)
    if given.suffix == ".pt":
        pt_path = given
        labels_path = given.with_name(given.name[: -len(".pt")] + ".labels.txt")
    else:
        pt_path, labels_path = ComPaths(given).pt, ComPaths(given).labels
    if not pt_path.is_file():
        raise DataError("COM tensor file not found", path=pt_path)
    try:
        tensor = torch.load(pt_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds of error for a bad file
        raise DataError(f"cannot read the COM tensor ({type(exc).__name__}: {exc})", path=pt_path) from None
    if not isinstance(tensor, torch.Tensor) or tensor.ndim != 2 or tensor.shape[0] != tensor.shape[1]:
        raise DataError("COM file does not hold a square 2-d tensor", path=pt_path)
    tensor = tensor.to(torch.float32)
    if labels_path.is_file():
        labels = labels_path.read_text(encoding="utf-8").splitlines()
        if len(labels) != tensor.shape[0]:
            raise DataError(f"{len(labels)} labels for a {tensor.shape[0]}x{tensor.shape[0]} matrix", path=labels_path)
    else:
        labels = _default_labels(int(tensor.shape[0]), pt_path)
    return tensor, labels
