"""Small hand-made graphs and golden-file readers for the simulator/teacher tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vnla_tools.io.connectivity import NavGraph, all_pairs

GOLDEN_TRACES = "mattersim_traces.jsonl"
GOLDEN_TEACHER = "teacher_trajectories.jsonl"


def make_graph(positions, edges, included=None, scan: str = "toy", ids=None, height: float = 1.0) -> NavGraph:
    """The tests' one graph builder: a NavGraph from positions and undirected edges (ids p0, p1, ... by default)."""
    pos = np.asarray(positions, dtype=np.float64)
    n = len(pos)
    inc = np.ones(n, dtype=bool) if included is None else np.asarray(included, dtype=bool)
    adjacency = np.zeros((n, n), dtype=bool)
    for i, j in edges:
        adjacency[i, j] = adjacency[j, i] = True
    adjacency &= inc[:, None] & inc[None, :]
    distances, next_hop = all_pairs(pos, adjacency)
    names = [f"p{i}" for i in range(n)] if ids is None else list(ids)
    return NavGraph(scan, names, pos, np.full(n, height), inc, adjacency, distances, next_hop)


def chain_edges(n: int) -> list[tuple[int, int]]:
    """Edges joining viewpoint k to k + 1."""
    return [(k, k + 1) for k in range(n - 1)]


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
