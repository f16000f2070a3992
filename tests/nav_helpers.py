"""Small hand-made graphs and golden-file readers for the simulator/teacher tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vnla_tools.io.connectivity import NavGraph, all_pairs

GOLDEN_TRACES = "mattersim_traces.jsonl"
GOLDEN_TEACHER = "teacher_trajectories.jsonl"


def make_graph(positions: list[tuple[float, float, float]], edges: list[tuple[int, int]], included=None, scan: str = "toy") -> NavGraph:
    """A NavGraph from explicit positions and undirected edges (ids p0, p1, ...)."""
    pos = np.asarray(positions, dtype=np.float64)
    n = len(pos)
    inc = np.ones(n, dtype=bool) if included is None else np.asarray(included, dtype=bool)
    adjacency = np.zeros((n, n), dtype=bool)
    for i, j in edges:
        adjacency[i, j] = adjacency[j, i] = True
    adjacency &= inc[:, None] & inc[None, :]
    distances, next_hop = all_pairs(pos, adjacency)
    return NavGraph(scan, [f"p{i}" for i in range(n)], pos, np.ones(n), inc, adjacency, distances, next_hop)


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
