"""VNLA's shortest-path navigation teacher (docs/reference/oracles.md §1), batched over a :class:`BatchSimulator`.

Goals are given as a padded int array [B, G] of viewpoint_ix (list positions in each episode's
scan), -1 marking unused slots. The nearest goal is the one with the smallest graph distance
from the current viewpoint; ties go to the earliest goal (strict ``<`` scan = ``argmin``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import NavGraph
from vnla_tools.nav.sim import BatchSimulator

TURN_LIMIT = math.pi / 6
MAX_ACTIONS = 499  # the generators' safety cap: the 500th loop pass breaks (docs/reference/datasets.md §2)


def nearest_goals(sim: BatchSimulator, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(nearest goal viewpoint_ix, next viewpoint_ix on the shortest path to it, distance) per episode.

    At the goal the "next viewpoint" is the goal itself. An episode without a reachable goal is a
    DataError naming it.
    """
    t = sim.tables
    goals = np.asarray(goals, dtype=np.intp)
    if goals.ndim != 2 or len(goals) != sim.batch_size:
        raise DataError(f"goals must have shape ({sim.batch_size}, G), got {goals.shape}", field="goals")
    size = (t.scan_offset[sim.scan_ix + 1] - t.scan_offset[sim.scan_ix])[:, None]
    valid = goals >= 0
    bad = np.flatnonzero((goals >= size).any(axis=1))
    if len(bad):
        raise DataError(f"episode {int(bad[0])}: goal viewpoint index out of range", field="goals")
    base = t.pair_base[sim.global_ix]
    dist = np.where(valid, t.distances_flat[base[:, None] + np.where(valid, goals, 0)], np.inf)
    pick = np.argmin(dist, axis=1)
    rows = np.arange(len(goals))
    best = dist[rows, pick]
    bad = np.flatnonzero(~np.isfinite(best))
    if len(bad):
        raise DataError(f"episode {int(bad[0])}: no goal is reachable from the current viewpoint", field="goals")
    goal = goals[rows, pick]
    return goal, t.next_hop_flat[base + goal], best


def next_actions(sim: BatchSimulator, goals: np.ndarray) -> np.ndarray:
    """The teacher's simulator action [B, 3] (index, heading delta, elevation delta) for every episode."""
    goal, nxt, _ = nearest_goals(sim, goals)
    b = sim.batch_size
    rows = np.arange(b)
    at_goal = goal == sim.viewpoint_ix
    match = sim.nav_ix == nxt[:, None]
    match[:, 0] = False
    visible = match.any(axis=1) & ~at_goal
    i = match.argmax(axis=1)
    rel_h = sim.nav_rel_heading[rows, i].astype(np.float64)
    rel_e = sim.nav_rel_elevation[rows, i].astype(np.float64)
    level = sim.view_index // 12
    # Not visible: level the camera first, then turn towards the next viewpoint's graph position.
    t = sim.tables
    delta = t.positions[sim.scan_base + nxt] - sim.position.astype(np.float64)
    tau = math.pi / 2 - np.arctan2(delta[:, 1], delta[:, 0])
    tau = np.where(tau < 0, tau + 2 * math.pi, tau)
    h = sim.heading
    turn_left = ((h > tau) & (h - tau < math.pi)) | ((tau > h) & (tau - h > math.pi))
    right = visible & (rel_h > TURN_LIMIT)
    left = visible & ~right & (rel_h < -TURN_LIMIT)
    turned = right | left
    up = visible & ~turned & (rel_e > TURN_LIMIT) & (level < 2)
    down = visible & ~turned & ~up & (rel_e < -TURN_LIMIT) & (level > 0)
    move = visible & ~turned & ~up & ~down
    hidden = ~visible & ~at_goal
    up |= hidden & (level == 0)
    down |= hidden & (level == 2)
    hidden_turn = hidden & (level == 1)
    out = np.zeros((b, 3), dtype=np.int64)
    out[:, 0] = np.where(move, i, 0)
    out[:, 1] = right.astype(np.int64) - left + np.where(hidden_turn, np.where(turn_left, -1, 1), 0)
    out[:, 2] = up.astype(np.int64) - down
    return out


def teacher_trajectory(
    graph: NavGraph,
    start_viewpoint: str,
    start_heading: float,
    goal_viewpoints: Sequence[str],
    max_actions: int = MAX_ACTIONS,
) -> tuple[list[list[int]], list[str]]:
    """Teacher rollout from (start, heading, elevation 0) to the nearest goal, ending with the stop.

    Returns the simulator actions (the last one ``[0, 0, 0]``) and the viewpoint after each action.
    """
    return teacher_trajectory_ordered(graph, start_viewpoint, start_heading, [list(goal_viewpoints)], max_actions)


def teacher_trajectory_ordered(
    graph: NavGraph,
    start_viewpoint: str,
    start_heading: float,
    goal_sets: Sequence[Sequence[str]],
    max_actions: int = MAX_ACTIONS,
) -> tuple[list[list[int]], list[str]]:
    """Teacher rollout through ordered goal sets: one stop (a no-op) at each set, finishing at the last."""
    return teacher_trajectories_batch(
        {graph.scan: graph}, [graph.scan], [start_viewpoint], [start_heading], [goal_sets], max_actions
    )[0]


def teacher_trajectories_batch(
    graphs: Mapping[str, NavGraph] | BatchSimulator,
    scans: Sequence[str],
    starts: Sequence[str],
    headings: Sequence[float] | np.ndarray,
    goal_sets_per_episode: Sequence[Sequence[Sequence[str]]],
    max_actions: int = MAX_ACTIONS,
) -> list[tuple[list[list[int]], list[str]]]:
    """Many teacher rollouts at once (same result as :func:`teacher_trajectory_ordered` per episode).

    ``graphs`` may be a prebuilt simulator (reused, its episodes replaced). Rollouts that hit the
    ``max_actions`` cap are returned partial (no final stop) with a warning, as the generators do.
    """
    n = len(scans)
    if not (len(starts) == len(headings) == len(goal_sets_per_episode) == n):
        raise DataError("scans, starts, headings and goal sets must have the same length", field="goal_sets")
    if n == 0:
        return []
    if isinstance(graphs, BatchSimulator):
        sim = graphs
    else:
        used = dict.fromkeys(scans)
        missing = [s for s in used if s not in graphs]
        if missing:
            raise DataError(f"unknown scan '{missing[0]}'", field="scan")
        sim = BatchSimulator({s: graphs[s] for s in used})
    goal_arr, n_sets = _goal_array(sim, scans, goal_sets_per_episode)
    sim.new_episodes(scans, starts, np.asarray(headings, dtype=np.float64))
    rows = np.arange(n)
    cur_set = np.zeros(n, dtype=np.intp)
    rec_rows, rec_actions, rec_vps = [], [], []
    for _ in range(max_actions):
        if not len(rows):
            break
        acts = next_actions(sim, goal_arr[rows, cur_set[rows]])
        sim.make_actions(acts)
        rec_rows.append(rows)
        rec_actions.append(acts)
        rec_vps.append(sim.viewpoint_ix)
        stop = ~acts.any(axis=1)
        last = stop & (cur_set[rows] == n_sets[rows] - 1)
        cur_set[rows[stop & ~last]] += 1
        if last.any():
            sim = sim.select(~last)
            rows = rows[~last]
    if len(rows):
        warnings.warn(f"{len(rows)} teacher rollouts hit the {max_actions}-action cap and were cut", stacklevel=2)
    return _split_records(sim, scans, n, rec_rows, rec_actions, rec_vps)


def _goal_array(
    sim: BatchSimulator, scans: Sequence[str], goal_sets: Sequence[Sequence[Sequence[str]]]
) -> tuple[np.ndarray, np.ndarray]:
    """[B, S, G] goal viewpoint_ix (-1 padded) and the number of goal sets per episode."""
    n_sets = np.array([len(sets) for sets in goal_sets], dtype=np.intp)
    if n_sets.size and n_sets.min() < 1:
        raise DataError(f"episode {int(np.argmin(n_sets))}: no goal set", field="goal_sets")
    width = max((len(g) for sets in goal_sets for g in sets), default=1)
    arr = np.full((len(scans), int(n_sets.max(initial=1)), width), -1, dtype=np.intp)
    for b, (scan, sets) in enumerate(zip(scans, goal_sets)):
        graph = sim.tables.graphs.get(scan)
        if graph is None:
            raise DataError(f"episode {b}: unknown scan '{scan}'", field="scan")
        for s, goals in enumerate(sets):
            if not goals:
                raise DataError(f"episode {b}: goal set {s} is empty", field="goal_sets")
            for k, vp in enumerate(goals):
                if vp not in graph.index:
                    raise DataError(f"episode {b}: unknown goal viewpoint '{vp}' in scan {scan}", field="goal_sets")
                arr[b, s, k] = graph.index[vp]
    return arr, n_sets


def _split_records(
    sim: BatchSimulator, scans: Sequence[str], n: int, rec_rows: list, rec_actions: list, rec_vps: list
) -> list[tuple[list[list[int]], list[str]]]:
    if not rec_rows:
        return [([], []) for _ in range(n)]
    rows = np.concatenate(rec_rows)
    order = np.argsort(rows, kind="stable")
    actions = np.concatenate(rec_actions)[order].tolist()
    vps = np.concatenate(rec_vps)[order].tolist()
    ends = np.cumsum(np.bincount(rows, minlength=n)).tolist()
    graphs = sim.tables.graphs
    out, start = [], 0
    for b in range(n):
        ids = graphs[scans[b]].ids
        end = ends[b]
        out.append((actions[start:end], [ids[v] for v in vps[start:end]]))
        start = end
    return out
