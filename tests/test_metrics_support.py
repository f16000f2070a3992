"""Builders of hand-made episode tables for the metrics and report tests (plus checks of them)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
import pyarrow as pa
from nav_helpers import chain_edges, make_graph

from vnla_tools.episodes import EPISODE_COLUMNS, EPISODE_SCHEMA
from vnla_tools.io.connectivity import NavGraph


def line_graph(n: int = 12, spacing: float = 1.0, scan: str = "line") -> NavGraph:
    """Viewpoints v0..v{n-1} on a straight corridor, ``spacing`` metres apart, edges between neighbours."""
    positions = np.zeros((n, 3))
    positions[:, 0] = np.arange(n) * spacing
    return make_graph(positions, chain_edges(n), scan=scan, ids=[f"v{i}" for i in range(n)], height=1.5)


def ordered_reference(graph: NavGraph, start: str, goals: Sequence[Sequence[str]]) -> list[str]:
    """Shortest path start -> G_1 -> ... -> G_N (goal sets), by dynamic programming over the sets."""
    sets = [[graph.ix(g) for g in gs] for gs in goals]
    cost = {graph.ix(start): (0.0, None)}
    layers = []
    for gs in sets:
        nxt = {}
        for g in gs:
            best = min(cost, key=lambda p: cost[p][0] + graph.distances[p, g])
            nxt[g] = (cost[best][0] + graph.distances[best, g], best)
        layers.append(nxt)
        cost = nxt
    end = min(cost, key=lambda g: cost[g][0])
    chain = [end]
    for layer in reversed(layers):
        chain.append(layer[chain[-1]][1])
    chain = chain[::-1]
    path = [chain[0]]
    for a, b in zip(chain, chain[1:]):
        path += graph.path_indices(a, b)[1:]
    return [graph.ids[i] for i in path]


def episode(
    graph: NavGraph,
    trajectory: Sequence[str],
    goals: Sequence[Sequence[str]],
    *,
    task_id: str = "t0",
    task_type: str = "asknav",
    seed: int = 0,
    split: str = "test_seen",
    rooms: dict[str, str] | None = None,
    regions: dict[str, int] | None = None,
    asks: Sequence[tuple[int, str]] = (),
    reference_path: Sequence[str] | None = None,
    short_path_length: int = -1,
    long_path_length: int = -1,
) -> dict:
    """One EPISODE_SCHEMA row computed from ``graph`` (graph distances, as the evaluator does)."""
    rooms = rooms or {}
    regions = regions or {}
    ix = [graph.ix(v) for v in trajectory]
    ref = list(reference_path) if reference_path is not None else ordered_reference(graph, trajectory[0], goals)
    rix = [graph.ix(v) for v in ref]
    goal_dists = [[float(graph.distances[p, [graph.ix(g) for g in gs]].min()) for p in ix] for gs in goals]
    goal_rooms = []
    for gs in goals:
        letters = {rooms.get(g, "") for g in gs}
        goal_rooms.append(letters.pop() if len(letters) == 1 else "")
    return {
        "task_id": task_id,
        "scan": graph.scan,
        "split": split,
        "seed": seed,
        "policy": "model",
        "task_type": task_type,
        "n_subtasks": len(goals),
        "trajectory": list(trajectory),
        "rooms": [rooms.get(v, "") for v in trajectory],
        "regions": [regions.get(v, -1) for v in trajectory],
        "step_lengths": [float(graph.distances[a, b]) for a, b in zip(ix, ix[1:])],
        "goal_viewpoints": [list(gs) for gs in goals],
        "goal_dists": goal_dists,
        "goal_rooms": goal_rooms,
        "goal_regions": [[regions.get(g, -1) for g in gs] for gs in goals],
        "actions": [4] * (len(trajectory) - 1),
        "ask_steps": [a for a, _ in asks],
        "ask_reasons": [r for _, r in asks],
        "time_budget": 25,
        "ask_budget": 5,
        "reference_path": ref,
        "reference_length": float(sum(graph.distances[a, b] for a, b in zip(rix, rix[1:]))),
        "reference_dists": [[float(graph.distances[p, r]) for r in rix] for p in ix],
        "short_path_length": short_path_length,
        "long_path_length": long_path_length,
    }


def table(rows: Sequence[dict]) -> pd.DataFrame:
    """Rows -> DataFrame, round-tripped through the parquet schema like ``episodes.parquet``."""
    return pa.Table.from_pylist(list(rows), schema=EPISODE_SCHEMA).to_pandas()


def vps(*numbers: int) -> list[str]:
    return [f"v{i}" for i in numbers]


def test_builder_rows_match_schema() -> None:
    g = line_graph()
    frame = table([episode(g, vps(0, 1, 2), [vps(3)])])
    assert tuple(frame.columns) == EPISODE_COLUMNS
    assert list(frame.loc[0, "reference_path"]) == vps(0, 1, 2, 3)
    assert frame.loc[0, "reference_length"] == 3.0


def test_ordered_reference_goes_through_sets_in_order() -> None:
    g = line_graph()
    assert ordered_reference(g, "v5", [vps(3, 9), vps(4)]) == vps(5, 4, 3, 4)
