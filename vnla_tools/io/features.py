"""Image-feature stores read by (scan, viewpoint index, view index) in batches, memory-mapped.

Two backings share one interface (:class:`FeatureStore`):

- **synthetic** (``img_features/synthetic/``, written by the world generator): per view the sparse
  (object label, weight) list of what it sees, the room-letter index of its viewpoint and a few
  fixed-seed picks from a noise bank; on read ``feature = weights @ L + room_scale * R[room] +
  noise_scale * (sum of the picked bank rows) / sqrt(picks)``, with random matrices ``L`` [289, dim],
  ``R`` [31, dim] and the bank [N, dim] drawn from the store's projection seed and ``dim``.
  Stores of format version 2 add each house's own appearance (``APPEARANCE_KEYS``, scales in the
  manifest): ``house_style * weights @ S_h`` (how the house's objects look), ``region_style * G_h[region]``
  (each room's decoration) and ``viewpoint_texture * T_h[viewpoint]``, with ``S_h`` [289, dim],
  ``G_h`` [regions, dim], ``T_h`` [viewpoints, dim] drawn per house from the projection seed. What is
  house-specific can be memorised in seen houses and is new in unseen ones, as with real images.
  Version-1 stores (no ``appearance`` key) read exactly as before.
- **real** (``img_features/ResNet-152-imagenet.tsv``, docs/reference/formats.md §6): base64 float32 36 x 2048 per
  viewpoint, converted once (streaming, validated, ``io/feature_tsv.py``) to a memory-mapped
  ``.npy`` (float32 or float16) plus a key list, beside the TSV or in a cache folder.

``viewpoint_ix`` is the viewpoint's list position in the scan's connectivity file; ``view_index`` is
the simulator's viewIndex 0..35.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix

from vnla_tools.camera import NUM_VIEWS
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import atomic_outputs, dumps_json
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.feature_tsv import (
    REAL_DIM,
    VIEWS,
    KeyCheck,
    conversion_lock,
    convert_tsv,
    is_fresh,
    store_paths,
    tsv_signature,
)
from vnla_tools.io.jsonfile import read_json, read_json_object

REAL_TSV = "ResNet-152-imagenet.tsv"
SYNTHETIC_DIR = "synthetic"
MANIFEST = "manifest.json"
SYNTHETIC_FORMAT = "vnla-synthetic-view-contents"
SYNTHETIC_ARRAYS = ("view_indptr", "view_labels", "view_weights", "view_room", "view_noise")
REGION_ARRAY = "view_region"  # format version 2: region index (within its house) of each view's viewpoint
APPEARANCE_KEYS = ("house_style", "region_style", "viewpoint_texture")
_APPEARANCE_STREAM = 2  # seed-sequence entry of the per-house appearance draws
MANIFEST_KEYS = (
    "default_dim",
    "projection_seed",
    "num_labels",
    "num_rooms",
    "noise_bank",
    "room_scale",
    "noise_scale",
    "scans",
)
Scans = Sequence[str] | np.ndarray


class FeatureStore(abc.ABC):
    """Common interface: ``dim``, ``features(...) -> [B, dim]`` float32, ``labels_in_view(...) -> [B, 289]``."""

    dim: int

    @abc.abstractmethod
    def features(
        self, scans: Sequence[str] | np.ndarray, viewpoint_ix: np.ndarray, view_index: np.ndarray
    ) -> np.ndarray:
        """Feature rows of the views ``(scans[b], viewpoint_ix[b], view_index[b])`` as float32 ``[B, dim]``."""

    @abc.abstractmethod
    def labels_in_view(
        self, scans: Sequence[str] | np.ndarray, viewpoint_ix: np.ndarray, view_index: np.ndarray
    ) -> np.ndarray:
        """Whether each accepted object label is in each view, bool ``[B, 289]``."""


def _batch(scans: Sequence[str] | np.ndarray, viewpoint_ix: np.ndarray, view_index: np.ndarray):
    names = np.asarray(scans, dtype=object).reshape(-1)
    vp = np.asarray(viewpoint_ix, dtype=np.int64).reshape(-1)
    view = np.asarray(view_index, dtype=np.int64).reshape(-1)
    if not (len(names) == len(vp) == len(view)):
        raise DataError(f"batch lengths differ: {len(names)} scans, {len(vp)} viewpoints, {len(view)} views")
    bad = np.flatnonzero((view < 0) | (view >= NUM_VIEWS))
    if len(bad):
        raise DataError(f"view index {view[bad[0]]} at batch position {bad[0]} is outside 0..35", field="view_index")
    uniq, inverse = (
        np.unique(names.astype(str), return_inverse=True) if len(names) else (np.array([], str), np.zeros(0, np.int64))
    )
    return uniq, inverse, vp, view


def _viewpoint_rows(
    uniq: np.ndarray, inverse: np.ndarray, vp: np.ndarray, table: dict[str, np.ndarray], what: str
) -> np.ndarray:
    """Per batch entry, ``table[scan][viewpoint_ix]`` (the first feature row of that viewpoint)."""
    for name in uniq:
        if name not in table:
            raise DataError(f"unknown scan '{name}' in {what}", field="scan")
    sizes = np.array([len(table[name]) for name in uniq], dtype=np.int64)
    out_of_range = np.flatnonzero((vp < 0) | (vp >= sizes[inverse]))
    if len(out_of_range):
        k = out_of_range[0]
        raise DataError(f"viewpoint index {vp[k]} out of range for scan {uniq[inverse[k]]}", field="viewpoint_ix")
    starts = np.concatenate([[0], np.cumsum(sizes)])
    flat = np.concatenate([table[name] for name in uniq]) if len(uniq) else np.zeros(0, np.int64)
    rows = flat[starts[inverse] + vp]
    missing = np.flatnonzero(rows < 0)
    if len(missing):
        k = missing[0]
        raise DataError(f"no features for viewpoint {vp[k]} of scan {uniq[inverse[k]]} in {what}", field="viewpoint_ix")
    return rows


# ---------------------------------------------------------------- synthetic store


def projection_matrices(
    seed: int, dim: int, num_labels: int, num_rooms: int, noise_bank: int
) -> tuple[np.ndarray, ...]:
    """The fixed random matrices of a synthetic store: labels [L, dim], rooms [R, dim], noise bank [N, dim]."""
    rng = np.random.default_rng([seed, dim])
    labels = rng.standard_normal((num_labels, dim), dtype=np.float32)
    rooms = rng.standard_normal((num_rooms, dim), dtype=np.float32)
    noise = rng.standard_normal((noise_bank, dim), dtype=np.float32)
    return labels, rooms, noise


def write_synthetic_store(
    folder: Path,
    scans: Sequence[str],
    viewpoint_counts: Sequence[int],
    indptr: Sequence[np.ndarray],
    labels: Sequence[np.ndarray],
    weights: Sequence[np.ndarray],
    rooms: Sequence[np.ndarray],
    noise: Sequence[np.ndarray],
    manifest: dict,
    regions: Sequence[np.ndarray] | None = None,
) -> None:
    """Write a synthetic store (one entry per scan in each sequence, rows ``viewpoint * 36 + view``).

    ``regions`` (per scan, the region index of each row's viewpoint) is required when ``manifest`` has
    an ``appearance`` entry (format version 2).
    """
    if "appearance" in manifest and regions is None:
        raise ValueError("a store with an appearance needs the region of every view")
    offsets, total, nnz = [], 0, 0
    pointers = []
    for ptr, count in zip(indptr, viewpoint_counts):
        offsets.append(total)
        pointers.append(ptr[:-1] + nnz)
        total += count * NUM_VIEWS
        nnz += int(ptr[-1])
    arrays: dict[str, np.ndarray] = {
        "view_indptr": np.concatenate(pointers + [np.array([nnz])]).astype(np.int64),
        "view_labels": np.concatenate(labels).astype(np.uint16),
        "view_weights": np.concatenate(weights).astype(np.float16),
        "view_room": np.concatenate(rooms).astype(np.uint8),
        "view_noise": np.concatenate(noise).astype(np.uint16),
    }
    names = list(SYNTHETIC_ARRAYS)
    if regions is not None:
        arrays[REGION_ARRAY] = np.concatenate(regions).astype(np.uint16)
        names.append(REGION_ARRAY)
    full = dict(manifest)
    full.update(
        {
            "format": SYNTHETIC_FORMAT,
            "rows": total,
            "scans": [
                {"scan": s, "offset": o, "viewpoints": int(c)} for s, o, c in zip(scans, offsets, viewpoint_counts)
            ],
        }
    )
    paths = [folder / f"{name}.npy" for name in names] + [folder / MANIFEST]
    with atomic_outputs(paths) as temps:
        for tmp, name in zip(temps, names):
            with open(tmp, "wb") as handle:
                np.save(handle, arrays[name], allow_pickle=False)
        temps[-1].write_text(dumps_json(full), encoding="utf-8")


class SyntheticFeatureStore(FeatureStore):
    """Projects stored view contents to ``dim`` floats on read."""

    def __init__(self, folder: Path, dim: int | None = None) -> None:
        path = folder / MANIFEST
        self.manifest = read_json_object(path, "feature store manifest")
        if self.manifest.get("format") != SYNTHETIC_FORMAT:
            raise DataError(
                f"not a synthetic feature store (format must be {SYNTHETIC_FORMAT})", path=path, field="format"
            )
        for key in MANIFEST_KEYS:
            if key not in self.manifest:
                raise DataError("missing key", path=path, field=key)
        self.dim = int(dim if dim is not None else self.manifest["default_dim"])
        if self.dim < 1:
            raise DataError(f"feature dim must be positive, got {self.dim}", field="dim")
        arrays = {}
        for name in SYNTHETIC_ARRAYS:
            file = folder / f"{name}.npy"
            if not file.exists():
                raise DataError("synthetic feature array missing", path=file)
            arrays[name] = np.load(file, mmap_mode="r")
        self.indptr, self.labels = arrays["view_indptr"], arrays["view_labels"]
        self.weights, self.room, self.noise = arrays["view_weights"], arrays["view_room"], arrays["view_noise"]
        self.num_labels = int(self.manifest["num_labels"])
        self.rows = {
            s["scan"]: s["offset"] + NUM_VIEWS * np.arange(s["viewpoints"], dtype=np.int64)
            for s in self.manifest["scans"]
        }
        self.label_proj, self.room_proj, self.noise_bank = projection_matrices(
            int(self.manifest["projection_seed"]),
            self.dim,
            self.num_labels,
            int(self.manifest["num_rooms"]),
            int(self.manifest["noise_bank"]),
        )
        self.room_scale = float(self.manifest["room_scale"])
        self.noise_scale = float(self.manifest["noise_scale"])
        self.appearance = self._appearance_scales(path)
        self.region = np.zeros(0, dtype=np.uint16)  # read only by version-2 stores
        if self.appearance:
            file = folder / f"{REGION_ARRAY}.npy"
            if not file.exists():
                raise DataError("synthetic feature array missing", path=file)
            self.region = np.load(file, mmap_mode="r")
        self.house_offsets = np.array([s["offset"] for s in self.manifest["scans"]], dtype=np.int64)
        self._house_draws: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _appearance_scales(self, path: Path) -> dict[str, float]:
        """The per-house appearance scales (empty for a version-1 store)."""
        if "appearance" not in self.manifest:
            return {}
        appearance = self.manifest["appearance"]
        if not isinstance(appearance, dict) or any(k not in appearance for k in APPEARANCE_KEYS):
            raise DataError(f"appearance needs {', '.join(APPEARANCE_KEYS)}", path=path, field="appearance")
        return {k: float(appearance[k]) for k in APPEARANCE_KEYS}

    def _house_matrices(self, house: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(``S_h`` [289, dim], ``G_h`` [regions, dim], ``T_h`` [viewpoints, dim]) of one house, drawn once."""
        if house not in self._house_draws:
            entry = self.manifest["scans"][house]
            start, count = int(entry["offset"]), int(entry["viewpoints"])
            regions = int(np.max(self.region[start : start + count * NUM_VIEWS], initial=0)) + 1
            rng = np.random.default_rng([int(self.manifest["projection_seed"]), self.dim, _APPEARANCE_STREAM, house])
            self._house_draws[house] = (
                rng.standard_normal((self.num_labels, self.dim), dtype=np.float32),
                rng.standard_normal((regions, self.dim), dtype=np.float32),
                rng.standard_normal((count, self.dim), dtype=np.float32),
            )
        return self._house_draws[house]

    def _add_appearance(self, out: np.ndarray, rows: np.ndarray, sparse: csr_matrix) -> None:
        """Add each row's house style, region style and viewpoint texture to ``out`` in place."""
        house_of = np.searchsorted(self.house_offsets, rows, side="right") - 1
        scale = self.appearance
        for house in np.unique(house_of):
            mine = np.flatnonzero(house_of == house)
            style, regions, texture = self._house_matrices(int(house))
            local = rows[mine] - self.house_offsets[house]
            region = np.asarray(self.region[rows[mine]], dtype=np.int64)
            extra = np.asarray(sparse[mine] @ style, dtype=np.float32) * np.float32(scale["house_style"])
            extra += regions[region] * np.float32(scale["region_style"])
            extra += texture[local // NUM_VIEWS] * np.float32(scale["viewpoint_texture"])
            out[mine] += extra

    def _rows(self, scans: Scans, viewpoint_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        uniq, inverse, vp, view = _batch(scans, viewpoint_ix, view_index)
        return _viewpoint_rows(uniq, inverse, vp, self.rows, "the synthetic feature store") + view

    def _sparse_labels(self, rows: np.ndarray) -> csr_matrix:
        """``[B, 289]`` sparse object weights of the given store rows."""
        starts = np.asarray(self.indptr[rows])
        counts = np.asarray(self.indptr[rows + 1]) - starts
        local = np.zeros(len(rows) + 1, dtype=np.int64)
        np.cumsum(counts, out=local[1:])
        flat = np.repeat(starts - local[:-1], counts) + np.arange(local[-1])
        labels = np.asarray(self.labels[flat], dtype=np.int64)
        weights = np.asarray(self.weights[flat], dtype=np.float32)
        return csr_matrix((weights, labels, local), shape=(len(rows), self.num_labels))

    def _dense_labels(self, rows: np.ndarray) -> np.ndarray:
        return self._sparse_labels(rows).toarray()

    def view_contents(
        self, scans: Scans, viewpoint_ix: np.ndarray, view_index: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(``[B, 289]`` object weights, ``[B]`` room-letter index) of each view, before projection."""
        rows = self._rows(scans, viewpoint_ix, view_index)
        return self._dense_labels(rows), np.asarray(self.room[rows], dtype=np.int64)

    def features(self, scans: Scans, viewpoint_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        rows = self._rows(scans, viewpoint_ix, view_index)
        sparse = self._sparse_labels(rows)
        out = np.asarray(sparse @ self.label_proj, dtype=np.float32)
        room = self.room_proj[np.asarray(self.room[rows], dtype=np.int64)]
        room *= np.float32(self.room_scale)
        out += room
        picks = np.asarray(self.noise[rows], dtype=np.int64)  # [B, terms] rows of the noise bank
        noise = self.noise_bank[picks].sum(axis=1)
        noise *= np.float32(self.noise_scale / np.sqrt(picks.shape[1]))
        out += noise
        if self.appearance:
            self._add_appearance(out, rows, sparse)
        return out

    def labels_in_view(self, scans: Scans, viewpoint_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        return self._dense_labels(self._rows(scans, viewpoint_ix, view_index)) > 0


# ---------------------------------------------------------------- real ResNet TSV store


def _connectivity_items(root: DataRoot, scan: str) -> list[dict]:
    path = root.connectivity_file(scan)
    if not path.exists():
        raise DataError(f"unknown scan '{scan}': no connectivity file", path=path)
    items = read_json(path, "connectivity file")
    if not isinstance(items, list) or not all(isinstance(item, dict) and "image_id" in item for item in items):
        raise DataError("every viewpoint needs an image_id", path=path, field="image_id")
    return items


def _connectivity_ids(root: DataRoot, scan: str) -> list[str]:
    return [item["image_id"] for item in _connectivity_items(root, scan)]


def graph_key_check(root: DataRoot, tsv: Path) -> KeyCheck:
    """A conversion check: every TSV row is a viewpoint of a scan's graph, every included graph viewpoint has a row."""

    def check(keys: list[str], lines: np.ndarray) -> None:
        scans = set(root.scans())
        ids: dict[str, list[dict]] = {scan: _connectivity_items(root, scan) for scan in sorted(scans)}
        known = {f"{scan}_{item['image_id']}" for scan, items in ids.items() for item in items}
        for key, line in zip(keys, lines.tolist()):
            if key not in known:
                scan = key.split("_", 1)[0]
                what = "viewpoint of no graph" if scan in scans else f"scan '{scan}' has no connectivity file"
                raise DataError(
                    f"{what}: {key}", path=tsv, line=line, field="viewpointId" if scan in scans else "scanId"
                )
        have = set(keys)
        for scan, items in ids.items():
            for item in items:
                if item.get("included", True) and f"{scan}_{item['image_id']}" not in have:
                    raise DataError(
                        f"included viewpoint {item['image_id']} has no row in {tsv.name}",
                        path=root.connectivity_file(scan),
                        field="image_id",
                    )

    return check


class RealFeatureStore(FeatureStore):
    """VNLA's ResNet-152 features through a memory-mapped ``.npy`` converted once (``io/feature_tsv.py``).

    ``dtype`` float16 halves the store on disk and in the page cache; rows are returned as float32.
    ``cache_dir`` puts the store outside the data root (see :func:`store_paths`).
    """

    def __init__(
        self, root: DataRoot, tsv: Path, dtype: str = "float32", cache_dir: Path | None = None, progress: bool = True
    ) -> None:
        self.dim = REAL_DIM
        self.root = root
        self.paths = store_paths(tsv, dtype, cache_dir)
        signature = tsv_signature(tsv, dtype)
        with conversion_lock(tsv):
            if not is_fresh(self.paths, signature):
                convert_tsv(tsv, self.paths, dtype, REAL_DIM, check=graph_key_check(root, tsv), progress=progress)
        self.matrix = np.load(self.paths.npy, mmap_mode="r")
        names = [k for k in self.paths.keys.read_text(encoding="utf-8").split("\n") if k]
        if self.matrix.shape != (len(names) * VIEWS, REAL_DIM):
            raise DataError(
                f"store shape {self.matrix.shape} does not match its {len(names)} keys", path=self.paths.npy
            )
        self.key_row = {name: i * VIEWS for i, name in enumerate(names)}
        self.rows: dict[str, np.ndarray] = {}

    def _table(self, scan: str) -> np.ndarray:
        if scan not in self.rows:
            ids = _connectivity_ids(self.root, scan)
            self.rows[scan] = np.array([self.key_row.get(f"{scan}_{vp}", -1) for vp in ids], dtype=np.int64)
        return self.rows[scan]

    def features(self, scans: Scans, viewpoint_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        uniq, inverse, vp, view = _batch(scans, viewpoint_ix, view_index)
        table = {name: self._table(str(name)) for name in uniq}
        rows = _viewpoint_rows(uniq, inverse, vp, table, REAL_TSV) + view
        return np.asarray(self.matrix[rows], dtype=np.float32)

    def labels_in_view(self, scans: Scans, viewpoint_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        raise DataError("labels_in_view needs a synthetic feature store; real ResNet features carry no object labels")


def open_feature_store(root: DataRoot, dim: int | None = None) -> FeatureStore:
    """The root's synthetic store if it has one, else its real ResNet TSV (``dim`` must be None or 2048).

    A real store uses the root's ``features_dtype`` and ``features_cache`` (``--features-dtype``,
    ``--features-cache``).
    """
    folder = root.features_dir / SYNTHETIC_DIR
    if (folder / MANIFEST).exists():
        return SyntheticFeatureStore(folder, dim)
    tsv = root.features_dir / REAL_TSV
    if tsv.exists():
        if dim not in (None, REAL_DIM):
            raise DataError(f"real ResNet features have dim {REAL_DIM}, not {dim}", path=tsv, field="dim")
        return RealFeatureStore(root, tsv, root.features_dtype, root.features_cache)
    raise DataError(f"no image features: expected {SYNTHETIC_DIR}/{MANIFEST} or {REAL_TSV}", path=root.features_dir)
