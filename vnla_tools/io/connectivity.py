"""Matterport connectivity JSON -> :class:`NavGraph` with all-pairs shortest paths (docs/reference/formats.md §3)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.sparse.csgraph import csgraph_from_dense, dijkstra

from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.jsonfile import read_json


@dataclass
class NavGraph:
    """One scan's navigation graph. Viewpoint ``ix`` = list position in the connectivity file.

    ``distances[a, b]`` is the shortest-path length in metres (``inf`` when unreachable) and
    ``next_hop[a, b]`` the second node of the shortest path a -> b (``a`` itself when a == b,
    -1 when unreachable); :meth:`shortest_path` follows ``next_hop``, so both always agree.
    """

    scan: str
    ids: list[str]
    positions: np.ndarray  # [n, 3] float64, pose entries 3, 7, 11
    heights: np.ndarray  # [n] float64
    included: np.ndarray  # [n] bool
    adjacency: np.ndarray  # [n, n] bool, symmetric: unobstructed and both included
    distances: np.ndarray = field(repr=False)  # [n, n] float64
    next_hop: np.ndarray = field(repr=False)  # [n, n] int32
    index: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.index = {vp: i for i, vp in enumerate(self.ids)}

    @property
    def num_viewpoints(self) -> int:
        return len(self.ids)

    @property
    def is_node(self) -> np.ndarray:
        """Viewpoints with at least one edge (the graph's nodes)."""
        return np.asarray(self.adjacency.any(axis=1))

    @property
    def edges(self) -> np.ndarray:
        """Undirected edges as an [E, 2] array with i < j."""
        i, j = np.nonzero(np.triu(self.adjacency, k=1))
        return np.stack([i, j], axis=1)

    @property
    def edge_lengths(self) -> np.ndarray:
        e = self.edges
        return np.linalg.norm(self.positions[e[:, 0]] - self.positions[e[:, 1]], axis=1)

    def ix(self, viewpoint: str) -> int:
        """List position of ``viewpoint``; a clear error when the scan has no such viewpoint."""
        try:
            return self.index[viewpoint]
        except KeyError:
            raise DataError(f"unknown viewpoint '{viewpoint}' in scan {self.scan}", field="viewpoint") from None

    def distance(self, a: str, b: str) -> float:
        """Shortest-path distance in metres between two viewpoint ids."""
        return float(self.distances[self.ix(a), self.ix(b)])

    def path_indices(self, a: int, b: int) -> list[int]:
        """Shortest path a -> b as viewpoint indices, both ends included."""
        if self.next_hop[a, b] < 0:
            raise DataError(f"no path between viewpoints {self.ids[a]} and {self.ids[b]} in scan {self.scan}")
        path = [a]
        while path[-1] != b:
            path.append(int(self.next_hop[path[-1], b]))
        return path

    def shortest_path(self, a: str, b: str) -> list[str]:
        """Shortest path between two viewpoint ids, both ends included."""
        return [self.ids[i] for i in self.path_indices(self.ix(a), self.ix(b))]


def all_pairs(positions: np.ndarray, adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All-pairs Dijkstra (scipy csgraph) -> (distances, next_hop), edge weight = 3-D distance."""
    n = len(positions)
    weights = np.linalg.norm(positions[:, None, :] - positions[None, :, :], axis=2)
    dense = np.where(adjacency, weights, np.inf)
    graph = csgraph_from_dense(dense, null_value=np.inf)
    distances, predecessors = dijkstra(graph, directed=False, return_predecessors=True)
    # predecessors[t, s] is the node before s on the path t -> s, i.e. the node after s on s -> t.
    next_hop = predecessors.T.astype(np.int32)
    reachable = np.isfinite(distances)
    next_hop[~reachable] = -1
    np.fill_diagonal(next_hop, np.arange(n, dtype=np.int32))
    return distances, next_hop


def _bool_list(value: object, n: int, path: Path, item: int, key: str) -> list[bool]:
    if not isinstance(value, list) or len(value) != n or not set(map(type, value)) <= {bool}:
        raise DataError(f"viewpoint {item}: expected a list of {n} booleans", path=path, field=key)
    return value


def parse_connectivity(path: str | Path, scan: str | None = None) -> NavGraph:
    """Read and validate one ``<scan>_connectivity.json`` file."""
    path = Path(path)
    scan = scan or path.name.replace("_connectivity.json", "")
    items = read_json(path, "connectivity file")
    if not isinstance(items, list) or not items:
        raise DataError("expected a non-empty JSON list of viewpoints", path=path)
    n = len(items)
    ids: list[str] = []
    positions = np.zeros((n, 3))
    heights = np.zeros(n)
    included = np.zeros(n, dtype=bool)
    unobstructed = np.zeros((n, n), dtype=bool)
    for k, item in enumerate(items):
        if not isinstance(item, dict):
            raise DataError(f"viewpoint {k}: expected an object", path=path)
        for key in ("image_id", "pose", "included", "unobstructed"):
            if key not in item:
                raise DataError(f"viewpoint {k}: missing key", path=path, field=key)
        if not isinstance(item["image_id"], str):
            raise DataError(f"viewpoint {k}: image_id must be a string", path=path, field="image_id")
        pose = item["pose"]
        if not isinstance(pose, list) or len(pose) != 16 or not all(isinstance(v, (int, float)) for v in pose):
            raise DataError(f"viewpoint {k}: pose must be 16 numbers", path=path, field="pose")
        if not isinstance(item["included"], bool):
            raise DataError(f"viewpoint {k}: included must be a boolean", path=path, field="included")
        ids.append(item["image_id"])
        positions[k] = (pose[3], pose[7], pose[11])
        heights[k] = float(item.get("height", 0.0) or 0.0)
        included[k] = item["included"]
        unobstructed[k] = _bool_list(item["unobstructed"], n, path, k, "unobstructed")
        if "visible" in item:
            _bool_list(item["visible"], n, path, k, "visible")
    if len(set(ids)) != n:
        raise DataError("duplicate image_id", path=path, field="image_id")
    both = included[:, None] & included[None, :]
    adjacency = unobstructed & both
    np.fill_diagonal(adjacency, False)
    asym = np.argwhere(adjacency != adjacency.T)
    if len(asym):
        i, j = asym[0]
        raise DataError(
            f"unobstructed is not symmetric between viewpoints {i} and {j}", path=path, field="unobstructed"
        )
    distances, next_hop = all_pairs(positions, adjacency)
    return NavGraph(scan, ids, positions, heights, included, adjacency, distances, next_hop)


def load_graphs(root: DataRoot | str | Path, scans: Iterable[str] | None = None) -> dict[str, NavGraph]:
    """Load the navigation graphs of a data root (all its scans by default)."""
    root = root if isinstance(root, DataRoot) else DataRoot(Path(root))
    names = list(scans) if scans is not None else root.scans()
    graphs = {}
    for scan in names:
        path = root.connectivity_file(scan)
        if not path.exists():
            raise DataError(f"unknown scan '{scan}': no connectivity file", path=path)
        graphs[scan] = parse_connectivity(path, scan)
    return graphs
