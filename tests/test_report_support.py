"""A tiny two-level house written in the real formats, and evaluated runs on it, for the report tests."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from test_metrics_support import episode, ordered_reference

from vnla_tools.episodes import EPISODE_SCHEMA
from vnla_tools.io.connectivity import NavGraph, parse_connectivity

SCAN = "tinyhouse"
ROOM_OF_COLUMN = "kkllbb"  # ground floor, by x column
UPSTAIRS = "aab"


def write_data_root(root: Path) -> NavGraph:
    """Ground floor 6x3 grid (z 1.5), a stair viewpoint (z 3.0), first floor 3x3 grid (z 4.5), 1.5 m apart."""
    points, rooms = [], []
    for i in range(6):
        for j in range(3):
            points.append((1.5 * i, 1.5 * j, 1.5))
            rooms.append(ROOM_OF_COLUMN[i])
    points.append((9.0, 0.0, 3.0))
    rooms.append("s")
    for i in range(3):
        for j in range(3):
            points.append((9.0 + 1.5 * i, 1.5 * j, 4.5))
            rooms.append(UPSTAIRS[i])
    pts = np.array(points)
    n = len(pts)
    gap = np.linalg.norm(pts[:, None] - pts[None], axis=2)
    adjacency = (gap > 0) & (gap < 2.2)
    stair = 18
    adjacency[stair] = adjacency[:, stair] = False
    for other in (15, 19):  # (7.5, 0, 1.5) and (9, 0, 4.5)
        adjacency[stair, other] = adjacency[other, stair] = True
    items = []
    for k in range(n):
        pose = [1.0, 0, 0, pts[k, 0], 0, 1.0, 0, pts[k, 1], 0, 0, 1.0, pts[k, 2], 0, 0, 0, 1.0]
        items.append(
            {
                "image_id": f"vp{k:02d}",
                "pose": pose,
                "included": True,
                "height": 1.5,
                "unobstructed": adjacency[k].tolist(),
                "visible": adjacency[k].tolist(),
            }
        )
    conn = root / "connectivity"
    conn.mkdir(parents=True)
    (conn / f"{SCAN}_connectivity.json").write_text(json.dumps(items))
    (conn / "scans.txt").write_text(SCAN + "\n")
    seg = root / "v1" / "scans" / SCAN / "house_segmentations"
    seg.mkdir(parents=True)
    region_ix = {letter: k for k, letter in enumerate(sorted(set(rooms)))}
    seg.joinpath("panorama_to_region.txt").write_text(
        "".join(f"{k} vp{k:02d} {region_ix[r]} {r}\n" for k, r in enumerate(rooms))
    )
    return parse_connectivity(conn / f"{SCAN}_connectivity.json")


def rooms_of(graph: NavGraph, root: Path) -> dict[str, str]:
    text = (root / "v1" / "scans" / SCAN / "house_segmentations" / "panorama_to_region.txt").read_text()
    return {line.split()[1]: line.split()[3] for line in text.splitlines()}


REASONS = ("deviate", "uncertain", "unmoved", "why_not", "arrive")


def random_rows(graph: NavGraph, rooms: dict[str, str], task_type: str, split: str, seed: int, n: int, skill: float):
    """``n`` episodes: the agent follows the reference path with probability ``skill`` per step, else wanders."""
    rng = np.random.default_rng([seed, n, len(split), len(task_type)])
    ids = graph.ids[:18]  # goals and starts on the ground floor; the stairs lead up
    n_sub = {"asknav": 1, "noroom": 1}.get(task_type, 2)
    rows = []
    for k in range(n):
        picks = rng.choice(len(ids), size=n_sub + 1, replace=False)
        start, goals = ids[picks[0]], [[ids[p]] for p in picks[1:]]
        ref = ordered_reference(graph, start, goals)
        traj, pos = [start], 0
        for _ in range(int(rng.integers(3, 22))):
            here = graph.ix(traj[-1])
            if pos + 1 < len(ref) and rng.random() < skill and ref[pos] == traj[-1]:
                pos += 1
                traj.append(ref[pos])
            elif rng.random() < 0.3:
                traj.append(traj[-1])  # a turn
            else:
                nbrs = np.flatnonzero(graph.adjacency[here])
                traj.append(graph.ids[int(rng.choice(nbrs))])
        steps = sorted(rng.choice(len(traj), size=int(rng.integers(0, 4)), replace=False).tolist())
        asks = [(int(s), REASONS[int(rng.integers(len(REASONS)))]) for s in steps]
        extra = {}
        if task_type == "implicit":
            extra = {"short_path_length": len(ref) + 1, "long_path_length": len(ref) + 7}
        rows.append(
            episode(
                graph,
                traj,
                goals,
                task_id=f"{split}-{k}",
                task_type=task_type,
                seed=seed,
                split=split,
                rooms=rooms,
                asks=asks,
                reference_path=ref,
                **extra,
            )
        )
    return rows


def write_run(
    runs: Path,
    name: str,
    graph: NavGraph,
    rooms: dict[str, str],
    task_type: str,
    data_root: Path,
    seeds=(1, 2),
    n: int = 12,
    skill: float = 0.8,
    config_extra: dict | None = None,
    com_file: Path | None = None,
) -> Path:
    """A run folder as ``vnla train`` + ``vnla evaluate`` leave it; ``com_file``: the COM matrix its manifest names."""
    run = runs / name
    run.mkdir(parents=True)
    config = {"task_kind": task_type, "data_root": str(data_root), **(config_extra or {})}
    (run / "config.json").write_text(json.dumps(config))
    if com_file is not None:
        (run / "manifest.json").write_text(json.dumps({"com_matrix": {"file": str(com_file)}}))
    for split in ("test_seen", "test_unseen"):
        rows = [r for s in seeds for r in random_rows(graph, rooms, task_type, split, s, n, skill)]
        folder = run / "eval" / split
        folder.mkdir(parents=True)
        pq.write_table(pa.Table.from_pylist(rows, schema=EPISODE_SCHEMA), folder / "episodes.parquet")
        (folder / "metrics.json").write_text(json.dumps({"radius": 2.0, "comparison": "<="}))
    return run


def test_tiny_house_has_two_levels_and_stairs(tmp_path: Path) -> None:
    graph = write_data_root(tmp_path / "data")
    assert graph.num_viewpoints == 28
    assert np.isfinite(graph.distances[0, 27])  # the stairs connect the floors
