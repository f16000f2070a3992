"""Labels in view from ``.house`` objects (real data): the COM detection loss's targets without a synthetic store.

An accepted object label is "in view" of (viewpoint, view index) when the centre of one of its
``.house`` objects (O lines, category → ``category_mapping_index`` → accepted object) lies inside
the MatterSim camera frustum of that view — depth > 0.1 m, 60° vertical field of view at 640×480 —
and within 8 m, the same test the synthetic world uses (``vnla_tools.camera.in_frustum``) **without**
its wall test (real houses have no wall geometry here), so it can over-count objects behind walls.
The camera sits at the viewpoint's connectivity position.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vnla_tools.camera import VIEW_RANGE_M, in_frustum, view_axes
from vnla_tools.io.connectivity import NavGraph
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.house import read_house
from vnla_tools.io.labels import accepted_objects, object_index_by_category_mapping


class HouseViewLabels:
    """``labels_in_view`` for any data root with ``.house`` files (same interface as the feature stores)."""

    def __init__(self, root: DataRoot, graphs: dict[str, NavGraph]) -> None:
        self.root = root
        self.graphs = graphs
        self.n_labels = len(accepted_objects())
        self._mapping = object_index_by_category_mapping()
        self._objects: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.forward, self.right, self.up = view_axes()

    def objects(self, scan: str) -> tuple[np.ndarray, np.ndarray]:
        """(centres [m, 3], accepted-object index [m]) of the scan's objects of accepted labels."""
        if scan not in self._objects:
            house = read_house(self.root.house_file(scan))
            cmi = house.categories["category_mapping_index"].to_numpy(np.int64)
            types = np.array([self._mapping.get(int(c), -1) for c in cmi], dtype=np.int64)
            category = house.objects["category"].to_numpy(np.int64)
            label = np.where((category >= 0) & (category < len(types)), types[np.clip(category, 0, None)], -1)
            keep = label >= 0
            centres = house.objects[["cx", "cy", "cz"]].to_numpy(np.float64)[keep]
            self._objects[scan] = (centres, label[keep])
        return self._objects[scan]

    def labels_in_view(self, scans: Sequence[str], viewpoint_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        """bool [B, 289]: accepted labels with an object centre in each view's frustum and range."""
        scan_of = np.asarray(scans, dtype=object).reshape(-1)
        vp = np.asarray(viewpoint_ix, dtype=np.int64).reshape(-1)
        view = np.asarray(view_index, dtype=np.int64).reshape(-1)
        out = np.zeros((len(vp), self.n_labels), dtype=bool)
        for scan in np.unique(scan_of):
            rows = np.flatnonzero(scan_of == scan)
            centres, label = self.objects(str(scan))
            if not len(label):
                continue
            offset = centres[None, :, :] - self.graphs[str(scan)].positions[vp[rows]][:, None, :]  # [b, m, 3]
            depth = np.einsum("bmk,bk->bm", offset, self.forward[view[rows]])
            x = np.einsum("bmk,bk->bm", offset, self.right[view[rows]])
            y = np.einsum("bmk,bk->bm", offset, self.up[view[rows]])
            seen = in_frustum(depth, x, y)
            seen &= np.linalg.norm(offset, axis=2) <= VIEW_RANGE_M
            b, m = np.nonzero(seen)
            out[rows[b], label[m]] = True
        return out
