"""Heatmaps of COM matrices: the full matrix beside a zoomed crop (dissertation Fig. 3.3.1, docs/reference/com.md §7)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vnla_tools.errors import DataError

Crop = tuple[tuple[int, int], tuple[int, int]]

DEFAULT_CROP_SIZE = 30
FULL_PANEL_MAX_TICKS = 48
FULL_PANEL_FONT = 7.5


def parse_crop(text: str, shape: tuple[int, int]) -> Crop:
    """Parse ``i0:i1,j0:j1`` (half-open row and column ranges) and check it against ``shape``."""
    try:
        rows, cols = text.split(",")
        i0, i1 = (int(v) for v in rows.split(":"))
        j0, j1 = (int(v) for v in cols.split(":"))
    except ValueError:
        raise DataError(f"crop {text!r} is not of the form i0:i1,j0:j1", field="crop") from None
    if not (0 <= i0 < i1 <= shape[0] and 0 <= j0 < j1 <= shape[1]):
        raise DataError(f"crop {text!r} is empty or outside the {shape[0]}x{shape[1]} matrix", field="crop")
    return (i0, i1), (j0, j1)


def densest_diagonal_window(matrix: np.ndarray, size: int = DEFAULT_CROP_SIZE) -> Crop:
    """The ``size`` x ``size`` window on the diagonal with the largest off-diagonal sum (first on ties)."""
    n = matrix.shape[0]
    size = min(size, n)
    off = np.array(matrix, dtype=np.float64)
    np.fill_diagonal(off, 0.0)
    padded = np.zeros((n + 1, n + 1))
    padded[1:, 1:] = off.cumsum(axis=0).cumsum(axis=1)
    starts = np.arange(n - size + 1)
    ends = starts + size
    sums = padded[ends, ends] - padded[starts, ends] - padded[ends, starts] + padded[starts, starts]
    start = int(np.argmax(sums))
    return (start, start + size), (start, start + size)


def _set_ticks(
    ax, rows: Sequence[int], cols: Sequence[int], labels: list[str], offset: tuple[int, int], fontsize: float
) -> None:
    ax.set_yticks([r - offset[0] for r in rows])
    ax.set_yticklabels([labels[r] for r in rows], fontsize=fontsize)
    ax.set_xticks([c - offset[1] for c in cols])
    ax.set_xticklabels([labels[c] for c in cols], fontsize=fontsize, rotation=45, ha="left", rotation_mode="anchor")
    ax.tick_params(axis="x", top=True, bottom=False, labeltop=True, labelbottom=False)


def plot_com_heatmap(
    matrix: np.ndarray,
    labels: Sequence[str],
    path: str | Path,
    crop: Crop | None = None,
    title: str = "Object co-occurrence matrix",
    value_label: str = "matrix value",
) -> Path:
    """Write a PNG: the full ``matrix`` (left) and the ``crop`` rows/columns zoomed (right).

    Tick labels are the item names as written (``air conditioner``); the full panel labels every
    k-th item (at most 48) so the labels stay legible, the zoomed panel labels every item. ``crop``
    defaults to the densest 30-item window on the diagonal. Yellow = high (viridis); one shared
    colour bar, labelled ``value_label``.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    matrix = np.asarray(matrix, dtype=np.float64)
    n_rows, n_cols = matrix.shape
    if len(labels) != n_rows or n_rows != n_cols:
        raise ValueError(f"need a square matrix with one label per row, got {matrix.shape} and {len(labels)} labels")
    (i0, i1), (j0, j1) = crop if crop is not None else densest_diagonal_window(matrix)
    names = [str(label) for label in labels]
    finite = matrix[np.isfinite(matrix)]
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)

    fig = Figure(figsize=(20, 10), dpi=120)
    full_ax, zoom_ax = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1, 1], "wspace": 0.35})
    image = full_ax.matshow(matrix, vmin=vmin, vmax=vmax, cmap="viridis")
    step = max(1, math.ceil(n_rows / FULL_PANEL_MAX_TICKS))
    _set_ticks(full_ax, range(0, n_rows, step), range(0, n_cols, step), names, (0, 0), fontsize=FULL_PANEL_FONT)
    full_ax.add_patch(Rectangle((j0 - 0.5, i0 - 0.5), j1 - j0, i1 - i0, fill=False, edgecolor="red", linewidth=1.2))
    full_ax.set_title(f"{title}\nfull {n_rows}x{n_cols} (labelled every {step} items)", fontsize=12, pad=60)

    zoom_ax.matshow(matrix[i0:i1, j0:j1], vmin=vmin, vmax=vmax, cmap="viridis")
    zoom_font = max(3.0, min(8.0, 420.0 / max(i1 - i0, j1 - j0)))
    _set_ticks(zoom_ax, range(i0, i1), range(j0, j1), names, (i0, j0), fontsize=zoom_font)
    zoom_ax.set_title(f"zoom: rows {i0}:{i1}, columns {j0}:{j1} (red box)", fontsize=12, pad=60)
    bar = fig.colorbar(image, ax=[full_ax, zoom_ax], shrink=0.7, pad=0.02)
    bar.set_label(value_label, fontsize=11)
    fig.savefig(path, format="png", bbox_inches="tight", metadata={"Software": None})
    return Path(path)
