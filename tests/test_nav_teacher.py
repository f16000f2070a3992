"""Shortest-path teacher: every golden teacher trajectory, ordered goal sets, batch = one-by-one."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from nav_helpers import GOLDEN_TEACHER, make_graph, read_jsonl

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import load_graphs
from vnla_tools.nav.sim import BatchSimulator
from vnla_tools.nav.teacher import (
    nearest_goals,
    next_actions,
    teacher_trajectories_batch,
    teacher_trajectory,
    teacher_trajectory_ordered,
)


@pytest.fixture(scope="module")
def golden(golden_dir):
    return read_jsonl(golden_dir / GOLDEN_TEACHER)


@pytest.fixture(scope="module")
def graphs(golden, real_root):
    return load_graphs(real_root, sorted({r["scan"] for r in golden}))


def test_every_golden_trajectory_action_for_action(golden, graphs):
    rolled = teacher_trajectories_batch(
        graphs,
        [r["scan"] for r in golden],
        [r["start_viewpoint"] for r in golden],
        [r["start_heading"] for r in golden],
        [[r["goal_viewpoints"]] for r in golden],
    )
    for b, (rec, (actions, viewpoints)) in enumerate(zip(golden, rolled)):
        assert actions == rec["actions"], f"episode {b}"
        assert viewpoints == rec["viewpoints"], f"episode {b}"
        assert actions[-1] == [0, 0, 0]


def test_golden_shortest_paths_and_distances(golden, graphs):
    for rec in golden:
        g = graphs[rec["scan"]]
        dists = [g.distance(rec["start_viewpoint"], v) for v in rec["goal_viewpoints"]]
        nearest = rec["goal_viewpoints"][int(np.argmin(dists))]
        assert g.shortest_path(rec["start_viewpoint"], nearest) == rec["shortest_path"]
        assert min(dists) == pytest.approx(rec["shortest_distance"], abs=1e-4)
        # The visited viewpoints are exactly the shortest path.
        visited = [rec["start_viewpoint"]] + [
            v for i, v in enumerate(rec["viewpoints"]) if v != ([rec["start_viewpoint"]] + rec["viewpoints"])[i]
        ]
        assert visited == rec["shortest_path"]


def test_single_trajectory_equals_batch(golden, graphs):
    for rec in golden[::40]:
        actions, viewpoints = teacher_trajectory(
            graphs[rec["scan"]], rec["start_viewpoint"], rec["start_heading"], rec["goal_viewpoints"]
        )
        assert actions == rec["actions"] and viewpoints == rec["viewpoints"]


def dedupe(start: str, viewpoints: list[str]) -> list[str]:
    out = [start]
    for v in viewpoints:
        if v != out[-1]:
            out.append(v)
    return out


def test_ordered_goal_sets_stop_once_per_set(golden, graphs):
    scans, starts, headings, sets = [], [], [], []
    rng = np.random.default_rng(3)
    for rec in golden[:60]:
        g = graphs[rec["scan"]]
        nodes = np.flatnonzero(g.is_node & np.isfinite(g.distances[g.ix(rec["start_viewpoint"])]))
        second = [g.ids[i] for i in rng.choice(nodes, size=2, replace=False)]
        scans.append(rec["scan"])
        starts.append(rec["start_viewpoint"])
        headings.append(rec["start_heading"])
        sets.append([rec["goal_viewpoints"], second])
    rolled = teacher_trajectories_batch(graphs, scans, starts, headings, sets)
    for b, (actions, viewpoints) in enumerate(rolled):
        g = graphs[scans[b]]
        stops = [i for i, a in enumerate(actions) if a == [0, 0, 0]]
        assert len(stops) == 2 and stops[1] == len(actions) - 1, f"episode {b}"
        first = viewpoints[stops[0]]
        d1 = [g.distance(starts[b], v) for v in sets[b][0]]
        assert first == sets[b][0][int(np.argmin(d1))]
        d2 = [g.distance(first, v) for v in sets[b][1]]
        last = sets[b][1][int(np.argmin(d2))]
        assert viewpoints[-1] == last
        expected = g.shortest_path(starts[b], first) + g.shortest_path(first, last)[1:]
        assert dedupe(starts[b], viewpoints) == dedupe(expected[0], expected[1:])
        if b < 8:  # the one-episode API gives the same rollout
            assert teacher_trajectory_ordered(g, starts[b], headings[b], sets[b]) == (actions, viewpoints)


def test_action_cap_returns_partial_rollouts(golden, graphs):
    rec = golden[0]
    with pytest.warns(UserWarning, match="cap"):
        actions, viewpoints = teacher_trajectory(
            graphs[rec["scan"]], rec["start_viewpoint"], rec["start_heading"], rec["goal_viewpoints"], max_actions=3
        )
    assert actions == rec["actions"][:3] and viewpoints == rec["viewpoints"][:3]


def test_rollout_already_at_goal_is_one_stop(golden, graphs):
    rec = golden[0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert teacher_trajectory(graphs[rec["scan"]], rec["start_viewpoint"], 0.0, [rec["start_viewpoint"]]) == (
            [[0, 0, 0]],
            [rec["start_viewpoint"]],
        )


@pytest.fixture()
def line_sim():
    # p0 - p1 - p2 along +y (p1 also 0.5 m up), p3 to the right of p0; p4 unreachable (no edges).
    graph = make_graph([(0, 0, 0), (0, 1, 0.5), (0, 2, 0), (1, 0, 0), (5, 5, 0)], [(0, 1), (1, 2), (0, 3)])
    return BatchSimulator({"toy": graph})


def test_teacher_rules(line_sim):
    sim = line_sim
    sim.new_episodes(
        ["toy"] * 7,
        ["p0", "p0", "p0", "p0", "p2", "p0", "p0"],
        [0, math.pi, math.pi / 2, 0, 0, 0, math.pi / 2],
        [0, 0, 0, -0.5, 0, 0, 0.5],
    )
    goals = np.array([[2, -1], [2, -1], [1, -1], [2, -1], [2, -1], [3, 2], [2, -1]])
    acts = next_actions(sim, goals)
    # 0: p1 ahead, 26.6 deg up (< 30): move to it. 1: facing away, h - tau = pi exactly: neither
    # left test holds, so right. 2: p1 at -90 deg, out of view: left. 3: looking down, p1 in view
    # but 56.6 deg above the camera: look up. 4: at the goal: stop. 5: nearest goal p3 (1 m, not
    # p2 at 2.2 m) lies 90 deg right, out of view: right. 6: looking up, p1 out of view: level first.
    assert acts.tolist() == [[1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, 0], [0, 1, 0], [0, 0, -1]]


def test_nearest_goal_ties_go_to_the_earliest(line_sim):
    graph = make_graph([(0, 0, 0), (1, 0, 0), (-1, 0, 0)], [(0, 1), (0, 2)])
    sim = BatchSimulator({"t": graph})
    sim.new_episodes(["t", "t"], ["p0", "p0"], [0, 0])
    goal, nxt, dist = nearest_goals(sim, np.array([[1, 2], [2, 1]]))
    assert goal.tolist() == [1, 2] and nxt.tolist() == [1, 2] and dist.tolist() == [1.0, 1.0]


def test_unreachable_or_bad_goals_are_data_errors(line_sim):
    line_sim.new_episodes(["toy", "toy"], ["p0", "p0"], [0, 0])
    with pytest.raises(DataError, match="episode 1: no goal is reachable"):
        next_actions(line_sim, np.array([[2], [4]]))
    with pytest.raises(DataError, match="episode 0: goal viewpoint index out of range"):
        next_actions(line_sim, np.array([[9], [2]]))
    with pytest.raises(DataError, match="unknown goal viewpoint"):
        teacher_trajectories_batch(line_sim, ["toy"], ["p0"], [0.0], [[["nope"]]])


def test_empty_batches(line_sim):
    assert teacher_trajectories_batch(line_sim, [], [], [], []) == []
    line_sim.new_episodes([], [], [])
    assert next_actions(line_sim, np.zeros((0, 1), dtype=int)).shape == (0, 3)
