"""BatchSimulator: golden MatterSim traces replayed step by step, pose snapping, errors, copies."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_helpers import GOLDEN_TRACES, make_graph, read_jsonl

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import load_graphs
from vnla_tools.nav.sim import CANDIDATE_COS, BatchSimulator, snap_elevation_level, snap_heading_step

TOL = 1e-4


@pytest.fixture(scope="module")
def traces(golden_dir):
    return read_jsonl(golden_dir / GOLDEN_TRACES)


@pytest.fixture(scope="module")
def golden_sim(traces, real_root):
    return BatchSimulator(load_graphs(real_root, sorted({r["scan"] for r in traces})))


def assert_states_match(sim: BatchSimulator, gold: list[dict], where: str) -> None:
    ids = sim.viewpoint_ids()
    assert ids == [g["viewpoint"] for g in gold], where
    assert sim.view_index.tolist() == [g["viewIndex"] for g in gold], where
    assert sim.step.tolist() == [g["step"] for g in gold], where
    np.testing.assert_allclose(sim.heading, [g["heading"] for g in gold], atol=TOL, rtol=0, err_msg=where)
    np.testing.assert_allclose(sim.elevation, [g["elevation"] for g in gold], atol=TOL, rtol=0, err_msg=where)
    for b, (state, g) in enumerate(zip(sim.states(), gold)):
        assert [n[0] for n in state["navigable"]] == [n[0] for n in g["navigable"]], f"{where}, episode {b}"
        ours = np.array([n[1:] for n in state["navigable"]])
        theirs = np.array([n[1:] for n in g["navigable"]])
        np.testing.assert_allclose(ours, theirs, atol=TOL, rtol=0, err_msg=f"{where}, episode {b}")
        assert state["viewpoint"] == g["viewpoint"] and state["view_index"] == g["viewIndex"]


def test_every_golden_trace_replays_exactly(traces, golden_sim):
    sim = golden_sim.copy()
    sim.new_episodes(
        [r["scan"] for r in traces],
        [r["start_viewpoint"] for r in traces],
        [r["start_heading"] for r in traces],
        [r["start_elevation"] for r in traces],
    )
    assert_states_match(sim, [r["initial_state"] for r in traces], "initial state")
    n_steps = len(traces[0]["steps"])
    assert all(len(r["steps"]) == n_steps for r in traces)
    for t in range(n_steps):
        sim.make_actions(np.array([r["steps"][t]["action"] for r in traces]))
        assert_states_match(sim, [r["steps"][t]["state"] for r in traces], f"step {t + 1}")


def test_array_interface_is_consistent(traces, golden_sim):
    sim = golden_sim.copy()
    sim.new_episodes(
        [r["scan"] for r in traces], [r["start_viewpoint"] for r in traces], [r["start_heading"] for r in traces]
    )
    t = sim.tables
    assert sim.nav_ix.shape == sim.nav_mask.shape == sim.nav_rel_heading.shape == (len(traces), sim.K)
    assert (sim.nav_ix[:, 0] == sim.viewpoint_ix).all()
    assert (sim.nav_mask.sum(axis=1) == sim.nav_count).all()
    assert (sim.nav_mask == (sim.nav_ix >= 0)).all()
    assert (sim.global_ix == t.scan_offset[sim.scan_ix] + sim.viewpoint_ix).all()
    assert (sim.nav_rel_distance[~sim.nav_mask] == 0).all()
    assert [sim.scans[s] for s in sim.scan_ix] == [r["scan"] for r in traces]


def reference_list(graph, i: int, view: int) -> list[tuple[int, float, float, float]]:
    """docs/reference/simulator.md §3 written out directly (float32 positions, as MatterSim)."""
    pos = graph.positions.astype(np.float32).astype(np.float64)
    h, e = (view % 12) * math.pi / 6, (view // 12 - 1) * math.pi / 6
    cx, cy = math.sin(h), math.cos(h)
    out = []
    for j in np.flatnonzero(graph.adjacency[i] & graph.included):
        dx, dy, dz = pos[j] - pos[i]
        horiz = math.hypot(dx, dy)
        if horiz == 0 or (dx * cx + dy * cy) / horiz < CANDIDATE_COS:
            continue
        rh = math.atan2(dx * cy - dy * cx, dx * cx + dy * cy)
        re = math.atan2(dz, horiz) - e
        out.append((math.hypot(rh, re), int(j), rh, re, math.sqrt(dx * dx + dy * dy + dz * dz)))
    return [(i, 0.0, 0.0, 0.0)] + [(j, rh, re, d) for _, j, rh, re, d in sorted(out)]


def test_tables_match_direct_computation_on_all_scans(real_root):
    graphs = load_graphs(real_root)
    sim = BatchSimulator(graphs)
    rng = np.random.default_rng(7)
    scan_ix = rng.integers(len(sim.scans), size=400)
    vps = np.array([rng.choice(np.flatnonzero(graphs[sim.scans[s]].included)) for s in scan_ix])
    views = rng.integers(36, size=400)
    sim.new_episodes_ix(scan_ix, vps, (views % 12) * math.pi / 6, (views // 12 - 1) * math.pi / 6)
    assert (sim.view_index == views).all()
    for b, state in enumerate(sim.states()):
        graph = graphs[sim.scans[scan_ix[b]]]
        ref = reference_list(graph, int(vps[b]), int(views[b]))
        assert [n[0] for n in state["navigable"]] == [graph.ids[j] for j, *_ in ref]
        np.testing.assert_allclose([n[1:] for n in state["navigable"]], [r[1:] for r in ref], atol=1e-5)


def test_heading_snaps_half_way_away_from_zero():
    inc = math.pi / 6
    halves = np.array([math.radians(30 * k + 15) for k in range(12)])
    exact = halves / inc == np.arange(12) + 0.5  # quotients that are exactly k + 0.5 in floating point
    assert exact.sum() >= 6
    assert snap_heading_step(halves[exact]).tolist() == [(k + 1) % 12 for k in np.flatnonzero(exact)]
    # Python's round() would give 0 and 2 for these quotients; MatterSim rounds 0.5 up.
    assert snap_heading_step([inc / 2, 2.5 * inc]).tolist() == [1, 3]
    assert snap_heading_step([inc / 2 - 1e-9, 2.5 * inc - 1e-9]).tolist() == [0, 2]
    assert snap_heading_step([2 * math.pi, 11.6 * inc, -inc, -0.4 * inc, 13 * inc]).tolist() == [0, 0, 11, 0, 1]


def test_elevation_snaps_with_exclusive_thresholds():
    t = math.pi / 12
    levels = snap_elevation_level([-math.pi / 6, -t - 1e-9, -t, 0.2, t, t + 1e-9, 0.3, 0.9])
    assert levels.tolist() == [0, 0, 1, 1, 1, 2, 2, 2]


@pytest.fixture()
def toy_sim():
    # p0 at the origin; p1 straight ahead (+y), p2 at 35 deg right, p3 behind, p4 not included.
    graph = make_graph(
        [
            (0, 0, 0),
            (0, 2, 0),
            (2 * math.sin(math.radians(35)), 2 * math.cos(math.radians(35)), 0),
            (0, -2, 0),
            (1, 1, 0),
        ],
        [(0, 1), (0, 2), (0, 3), (0, 4)],
        included=[1, 1, 1, 1, 0],
    )
    return BatchSimulator({"toy": graph})


def test_turns_wrap_and_looks_saturate_but_count(toy_sim):
    toy_sim.new_episodes(["toy"], ["p0"], [0.0])
    toy_sim.make_actions([[0, -1, 0]])
    assert toy_sim.view_index.tolist() == [12 + 11]
    assert toy_sim.heading[0] == pytest.approx(11 * math.pi / 6)
    toy_sim.make_actions([[0, 1, 1]])
    toy_sim.make_actions([[0, 0, 5]])  # only the sign counts; already at +30 deg: no-op
    assert toy_sim.view_index.tolist() == [24] and toy_sim.step.tolist() == [3]
    assert toy_sim.elevation[0] == pytest.approx(math.pi / 6)


def test_move_keeps_pose_and_move_with_turn_applies_both(toy_sim):
    toy_sim.new_episodes(["toy"], ["p0"], [0.0])
    assert toy_sim.states()[0]["navigable"][1][0] == "p1"
    assert [n[0] for n in toy_sim.states()[0]["navigable"]] == ["p0", "p1", "p2"]
    toy_sim.make_actions([[2, 1, 0]])
    state = toy_sim.states()[0]
    assert state["viewpoint"] == "p2" and state["view_index"] == 13 and state["step"] == 1


def test_non_included_neighbour_is_never_navigable(toy_sim):
    toy_sim.new_episodes(["toy"] * 12, ["p0"] * 12, np.arange(12) * math.pi / 6)
    assert not (toy_sim.nav_ix == 4).any()


def test_bad_action_index_names_the_episode(toy_sim):
    toy_sim.new_episodes(["toy"] * 4, ["p0", "p0", "p3", "p0"], [0.0, 0.0, math.pi, math.pi])
    before = toy_sim.viewpoint_ix.copy()
    with pytest.raises(DataError, match=r"episode 2: navigable index 1 not in 0\.\.0"):
        toy_sim.make_actions([[1, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0]])
    with pytest.raises(DataError, match=r"episode 1: navigable index -1"):
        toy_sim.make_actions([[0, 0, 0], [-1, 0, 0], [0, 0, 0], [0, 0, 0]])
    with pytest.raises(DataError, match="shape"):
        toy_sim.make_actions([[0, 0, 0]])
    assert (toy_sim.viewpoint_ix == before).all() and (toy_sim.step == 0).all()


def test_bad_starts_are_data_errors(toy_sim):
    with pytest.raises(DataError, match="episode 1: unknown viewpoint"):
        toy_sim.new_episodes(["toy", "toy"], ["p0", "nope"], [0, 0])
    with pytest.raises(DataError, match="episode 0: unknown scan"):
        toy_sim.new_episodes(["other"], ["p0"], [0])
    with pytest.raises(DataError, match="episode 0: start viewpoint is not included"):
        toy_sim.new_episodes(["toy"], ["p4"], [0])
    with pytest.raises(DataError, match="out of range"):
        toy_sim.new_episodes_ix([0], [9], [0])


def test_copy_and_select_are_independent(toy_sim):
    toy_sim.new_episodes(["toy", "toy", "toy"], ["p0", "p1", "p3"], [0, 0, 0])
    look = toy_sim.copy()
    look.make_actions([[1, 0, 0], [0, 1, 0], [0, 0, 1]])
    assert toy_sim.step.tolist() == [0, 0, 0] and toy_sim.viewpoint_ids() == ["p0", "p1", "p3"]
    assert look.viewpoint_ids() == ["p1", "p1", "p3"] and look.tables is toy_sim.tables
    part = look.select(np.array([False, True, True]))
    assert part.viewpoint_ids() == ["p1", "p3"] and part.view_index.tolist() == [13, 24]
    part.make_actions([[0, 0, 0], [0, 0, 0]])
    assert look.step.tolist() == [1, 1, 1] and part.step.tolist() == [2, 2]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.integers(0, 5), st.floats(0, 1)), min_size=1, max_size=30), st.integers(0, 10**6))
def test_random_walks_keep_list_invariants(golden_sim, moves, seed):
    sim = golden_sim.copy()
    rng = np.random.default_rng(seed)
    g = sim.tables.graphs[sim.scans[0]]
    sim.new_episodes(
        [sim.scans[0]] * 3, [g.ids[i] for i in rng.choice(np.flatnonzero(g.included), 3)], rng.random(3) * 7 - 0.5
    )
    turns = [[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [0, 0, 0]]
    for kind, u in moves:
        acts = np.array([turns[kind]] * 3) if kind < 5 else np.zeros((3, 3), dtype=int)
        if kind == 5:
            acts[:, 0] = np.minimum((u * sim.nav_count).astype(int), sim.nav_count - 1)
        sim.make_actions(acts)
        key = np.hypot(sim.nav_rel_heading, sim.nav_rel_elevation)
        assert (np.diff(key, axis=1)[sim.nav_mask[:, 1:]] >= 0).all()  # sorted (the mask is a prefix)
        assert (np.abs(sim.nav_rel_heading[sim.nav_mask]) <= math.radians(40) + 1e-6).all()
        assert (sim.nav_ix[:, 0] == sim.viewpoint_ix).all()
        np.testing.assert_allclose(sim.heading, (sim.view_index % 12) * math.pi / 6, rtol=0, atol=1e-12)
    assert (sim.step == len(moves)).all()
