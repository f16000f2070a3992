"""Tiny hand-built houses for the multi-priority generator tests."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
from nav_helpers import chain_edges, make_graph

from vnla_tools.io.connectivity import NavGraph
from vnla_tools.nav.teacher import teacher_trajectory_ordered

EAST = math.pi / 2  # heading facing +x


def line_graph(n: int, scan: str = "tiny", spacing: float = 2.0) -> NavGraph:
    """Viewpoints 0..n-1 on the x axis, ``spacing`` metres apart, each joined to its neighbours."""
    positions = np.array([[spacing * k, 0.0, 1.5] for k in range(n)])
    return make_graph(positions, chain_edges(n), scan=scan, ids=[f"{scan}{k:04d}" for k in range(n)], height=1.5)


def item(
    graph: NavGraph,
    path_id: int,
    start: int,
    goals: list[int],
    heading: float = EAST,
    region: int = 0,
    end_region: int | list[int] = 1,
    name: str = "a",
    object_name: str = "chair",
) -> dict:
    """An original task item (only the fields multi-priority generation reads need to be right)."""
    ends = end_region if isinstance(end_region, list) else [end_region]
    return {
        "scan": graph.scan,
        "path_id": path_id,
        "paths": [graph.shortest_path(graph.ids[start], graph.ids[g]) for g in goals],
        "heading": heading,
        "instructions": [f"find a {object_name} {path_id} ."],
        "object_name": object_name,
        "object_indices": [path_id],
        "end_regions": ends,
        "end_region_name": f"room{ends[0]}",
        "start_region": region,
        "start_region_name": f"room{region}",
        "trajectories": [[[0, 0, 0]] for _ in goals],
    }


def nx_graph(graph: NavGraph) -> nx.Graph:
    g = nx.Graph()
    for a, b in graph.edges:
        g.add_edge(int(a), int(b), weight=float(np.linalg.norm(graph.positions[a] - graph.positions[b])))
    return g


def teacher_length(graph: NavGraph, start: int, heading: float, goals: list[int]) -> int:
    """Length of the ordered single-goal teacher rollout, from the reference teacher."""
    actions, _ = teacher_trajectory_ordered(graph, graph.ids[start], heading, [[graph.ids[g]] for g in goals])
    return len(actions)


def write_connectivity(root, graph: NavGraph) -> None:
    """Write ``graph`` as ``<root>/connectivity/<scan>_connectivity.json`` (docs/reference/formats.md §3)."""
    import json
    from pathlib import Path

    folder = Path(root) / "connectivity"
    folder.mkdir(parents=True, exist_ok=True)
    items = []
    for k, vp in enumerate(graph.ids):
        x, y, z = graph.positions[k]
        pose = [1.0, 0.0, 0.0, float(x), 0.0, 1.0, 0.0, float(y), 0.0, 0.0, 1.0, float(z), 0.0, 0.0, 0.0, 1.0]
        row = [bool(v) for v in graph.adjacency[k]]
        items.append(
            {"image_id": vp, "pose": pose, "included": True, "visible": row, "unobstructed": row, "height": 1.5}
        )
    (folder / f"{graph.scan}_connectivity.json").write_text(json.dumps(items))
