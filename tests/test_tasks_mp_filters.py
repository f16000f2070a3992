"""Multi-priority filters on tiny hand-built houses: each filter fires, and exactly on the right candidates.

Expectations are computed independently: networkx shortest paths and the reference teacher
(:func:`teacher_trajectory_ordered`), one candidate at a time.
"""

from __future__ import annotations

import itertools
import random
from collections import Counter

import networkx as nx
import numpy as np
import pytest
from mp_helpers import EAST, item, line_graph, nx_graph, teacher_length

from vnla_tools.nav.teacher import teacher_trajectory_ordered
from vnla_tools.tasks import mp_implicit
from vnla_tools.tasks.mp_common import (
    CODE_REASON,
    GOAL_ADJACENT,
    NOT_SHORTER,
    ON_PATH,
    START_ADJACENT,
    WINDOW,
    HouseContext,
    Window,
    group_houses,
    window_for,
)
from vnla_tools.tasks.mp_explicit import (
    ExplicitParams,
    _decode_tuples,
    candidate_chunks,
    explicit_house,
    explicit_tasks,
)
from vnla_tools.tasks.mp_implicit import ImplicitParams, _draw, _Walk, implicit_house, implicit_tasks
from vnla_tools.tasks.mp_legs import HouseLegs, hop_counts, start_states

SPEC_KEYS = {
    "scan",
    "instruction",
    "start_viewpoint",
    "initial_heading",
    "start_region",
    "start_region_name",
    "first_goal_viewpoints",
    "second_goal_viewpoints",
    "first_end_regions",
    "first_end_region_name",
    "second_end_region",
    "second_end_region_name",
    "first_object_name",
    "second_object_name",
    "first_object_indices",
    "second_object_indices",
    "paths",
    "trajectories",
    "source_path_ids",
}


def explicit_house_fixture():
    g = line_graph(40)
    specs = [
        (0, [5]),
        (3, [6]),
        (0, [1]),
        (8, [12]),
        (2, [7]),
        (20, [39]),
        (0, [38]),
        (1, [2]),
        (10, [14, 16]),
        (9, [15]),
    ]
    items = [item(g, 100 + k, s, goals) for k, (s, goals) in enumerate(specs)]
    return g, group_houses(items, {g.scan: g}, "tiny.json")[0]


def expected_explicit(g, house, window: Window, n_sub: int = 2):
    """(removed Counter, valid tuples) by brute force, candidate by candidate."""
    nxg = nx_graph(g)
    removed, valid = Counter(), []
    for cand in itertools.combinations(range(len(house.items)), n_sub):
        members = [house.items[i] for i in cand]
        reason = None
        for combo in itertools.product(*(m.goals for m in members)):
            prev = members[0].start
            for k, goal in enumerate(combo):
                if len(nx.shortest_path(nxg, prev, goal, weight="weight")) < 3:
                    reason = START_ADJACENT if k == 0 else GOAL_ADJACENT
                    break
                prev = goal
            if reason is None:
                length = teacher_length(g, members[0].start, members[0].heading, list(combo))
                if not window.lo <= length - window.offset <= window.hi:
                    reason = WINDOW
            if reason is not None:
                break
        if reason is None:
            valid.append(cand)
        else:
            removed[reason] += 1
    return removed, valid


def test_explicit_filters_fire_exactly_on_the_right_candidates():
    g, house = explicit_house_fixture()
    window = window_for("explicit", 2, None, None)
    outcome = explicit_house(house, ExplicitParams(window=window, chunk=7), "s")
    removed, valid = expected_explicit(g, house, window)
    assert outcome.removed == removed
    assert outcome.records == valid
    assert outcome.candidates == len(list(itertools.combinations(range(len(house.items)), 2)))
    # the hand-designed cases: each filter fires where it must
    assert (0, 1) not in valid and (0, 3) in valid and (0, 4) not in valid and (6, 7) not in valid
    assert all(r not in valid for r in [(2, j) for j in range(3, 10)])
    assert removed[START_ADJACENT] > 0 and removed[GOAL_ADJACENT] > 0 and removed[WINDOW] > 0


def test_explicit_window_reading_changes_exactly_the_boundary_cases():
    g, house = explicit_house_fixture()
    for counts_final_stop in (True, False):
        window = window_for("explicit", 2, counts_final_stop, None)
        outcome = explicit_house(house, ExplicitParams(window=window), "s")
        removed, valid = expected_explicit(g, house, window)
        assert (outcome.removed, outcome.records) == (removed, valid)


def test_explicit_tasks_match_the_reference_teacher_and_spec_keys():
    g, house = explicit_house_fixture()
    outcome = explicit_house(house, ExplicitParams(), "s")
    tasks = explicit_tasks(house, outcome.records)
    assert tasks
    for record, task in zip(outcome.records, tasks):
        t1, t2 = (house.items[i] for i in record)
        assert set(task) == SPEC_KEYS
        assert task["instruction"] == f"first {t1.instruction} then {t2.instruction}"
        assert task["source_path_ids"] == [t1.path_id, t2.path_id]
        assert task["second_end_region"] == t2.end_regions
        combos = list(itertools.product(t1.goals, t2.goals))
        assert len(task["paths"]) == len(task["trajectories"]) == len(combos)
        for (a, b), path, trajectory in zip(combos, task["paths"], task["trajectories"]):
            ref, _ = teacher_trajectory_ordered(g, g.ids[t1.start], t1.heading, [[g.ids[a]], [g.ids[b]]])
            assert trajectory == ref and trajectory.count([0, 0, 0]) == 2
            assert path == g.shortest_path(g.ids[t1.start], g.ids[a]) + g.shortest_path(g.ids[a], g.ids[b])[1:]


def test_per_house_cap_stops_at_the_first_valid_candidates():
    g, house = explicit_house_fixture()
    full = explicit_house(house, ExplicitParams(), "s")
    capped = explicit_house(house, ExplicitParams(cap=3), "s")
    assert capped.records == full.records[:3]
    assert capped.candidates < full.candidates


def test_three_subtasks_check_every_leg_and_scale_the_window():
    g = line_graph(40)
    specs = [(0, [5]), (8, [12]), (20, [30]), (11, [13]), (31, [3])]
    house = group_houses([item(g, 10 + k, s, goals) for k, (s, goals) in enumerate(specs)], {g.scan: g}, "t.json")[0]
    window = window_for("explicit", 3, None, None)
    assert (window.lo, window.hi, window.offset) == (15, 75, 1)
    outcome = explicit_house(house, ExplicitParams(n_subtasks=3, window=window), "s")
    removed, valid = expected_explicit(g, house, window, n_sub=3)
    assert (outcome.removed, outcome.records) == (removed, valid)
    assert (0, 1, 2) in valid and (0, 1, 3) not in valid  # leg 12 -> 13 is adjacent (third leg)
    task = explicit_tasks(house, [(0, 1, 2)])[0]
    assert task["num_subtasks"] == 3
    assert task["goal_viewpoints_per_subtask"] == [[g.ids[5]], [g.ids[12]], [g.ids[30]]]
    assert task["instruction"].count(" then ") == 2 and task["instruction"].startswith("first find")
    assert task["trajectories"][0].count([0, 0, 0]) == 3
    assert not any(k.startswith(("first_", "second_")) for k in task)


@pytest.mark.parametrize("n_items,n_sub", [(5, 2), (5, 3), (4, 4)])
def test_shuffled_pairing_visits_every_ordered_tuple_once(n_items, n_sub):
    total = int(np.prod([n_items - k for k in range(n_sub)]))
    tuples = {tuple(t) for t in _decode_tuples(np.arange(total), n_items, n_sub).tolist()}
    assert tuples == set(itertools.permutations(range(n_items), n_sub))
    params = ExplicitParams(n_subtasks=n_sub, pairing="shuffled", chunk=3)
    order = [tuple(t) for chunk in candidate_chunks(n_items, params, "x") for t in chunk.tolist()]
    assert sorted(order) == sorted(tuples) and order != sorted(order)
    assert order == [tuple(t) for chunk in candidate_chunks(n_items, params, "x") for t in chunk.tolist()]


def implicit_fixture():
    """Regions: 0 = viewpoints 0..9, 1 = 10..19, 2 = 20..29 on a 30-viewpoint line."""
    g = line_graph(30)
    region = lambda v: v // 10  # noqa: E731
    starts = [(4, EAST), (5, 0.0), (12, EAST), (25, -EAST)]
    goals = [6, 2, 8, 15, 11, 25, 28, 3]
    items = [
        item(
            g,
            200 + k,
            s,
            [goals[k % len(goals)]],
            heading=h,
            region=region(s),
            end_region=region(goals[k % len(goals)]),
        )
        for k, (s, h) in enumerate(starts)
    ]
    items += [item(g, 300 + k, 0, [v], region=0, end_region=region(v)) for k, v in enumerate(goals)]
    return g, group_houses(items, {g.scan: g}, "imp.json")[0]


def test_implicit_checks_match_brute_force():
    from vnla_tools.nav.teacher import teacher_trajectories_batch

    g, house = implicit_fixture()
    ctx = HouseContext(house)
    nxg = nx_graph(g)
    window = window_for("implicit", 2, None, None)
    assert (window.lo, window.hi, window.offset) == (10, 50, 0)
    n = len(house.items)
    triples = [
        (s, a, b) for s in range(4) for a in range(n) for b in range(n) if house.items[a].goals != house.items[b].goals
    ]
    starts = np.array([house.items[s].start for s, _, _ in triples])
    headings = np.array([house.items[s].heading for s, _, _ in triples])
    code, order, short, long = mp_implicit.evaluate(
        ctx, starts, headings, np.array([[t[1], t[2]] for t in triples]), window
    )
    assert (order == [0, 1]).all()  # two subtasks: the reference order is start -> near -> far
    goal = lambda k: g.ids[house.items[k].goals[0]]  # noqa: E731
    ref = teacher_trajectories_batch(
        {g.scan: g},
        [g.scan] * (2 * len(triples)),
        [g.ids[v] for v in starts] * 2,
        np.concatenate([headings, headings]),
        [[[goal(a)], [goal(b)]] for _, a, b in triples] + [[[goal(b)], [goal(a)]] for _, a, b in triples],
    )
    seen = Counter()
    for j, (s, a, b) in enumerate(triples):
        st, near, far = house.items[s], house.items[a].goals[0], house.items[b].goals[0]
        ref_short, ref_long = len(ref[j][0]), len(ref[len(triples) + j][0])
        if near in nx.shortest_path(nxg, st.start, far, weight="weight"):
            want = ON_PATH
        elif len(nx.shortest_path(nxg, st.start, near, weight="weight")) < 3:
            want = START_ADJACENT
        elif len(nx.shortest_path(nxg, near, far, weight="weight")) < 3:
            want = GOAL_ADJACENT
        else:
            want = WINDOW if not 10 <= ref_short <= 50 else (NOT_SHORTER if ref_short >= ref_long else None)
        assert CODE_REASON.get(int(code[j])) == want, (s, a, b)
        if want in (None, NOT_SHORTER):  # long = the worst order's length
            assert (short[j], long[j]) == (ref_short, max(ref_short, ref_long))
        seen[want] += 1
    assert all(seen[r] > 0 for r in (ON_PATH, START_ADJACENT, GOAL_ADJACENT, WINDOW, NOT_SHORTER, None))


def test_implicit_budget_loop():
    walk = _Walk()
    for _ in range(4):
        walk.consume(False)
    assert not walk.done
    walk.consume(False)
    assert walk.done
    walk = _Walk()
    walk.consume(False)
    walk.consume(True)  # first success: budget back to 15
    assert walk.budget == 15
    walk.consume(True)  # later successes cost nothing
    for _ in range(14):
        walk.consume(False)
    assert not walk.done
    walk.consume(False)
    assert walk.done


def test_implicit_draw_order():
    ends = {0: [3, 4, 5], 1: [7], 2: [8, 9]}
    regions = sorted(ends)
    a, b = random.Random(7), random.Random(7)
    for _ in range(50):
        got = _draw(a, 2, ends[0], regions, ends, 0)
        near, r_far = b.choice(ends[0]), b.choice(regions)
        if r_far == 0:
            assert got == ((), ())
        else:
            far = b.choice(ends[r_far])
            assert got == ((near, far), (near, far) if b.random() >= 0.5 else (far, near))


def test_implicit_house_tasks_obey_every_rule_and_are_deterministic():
    g, house = implicit_fixture()
    params = ImplicitParams()
    first = implicit_house(house, params, seed=3, scope="seen")
    again = implicit_house(house, params, seed=3, scope="seen")
    assert first.records and first.records == again.records and first.removed == again.removed
    assert implicit_house(house, params, seed=4, scope="seen").records != first.records
    tasks = implicit_tasks(house, first.records)
    instructions = {it.instruction for it in house.items}
    for task in tasks:
        start, near, far = (
            g.index[task[k]] if k == "start_viewpoint" else g.index[task[k][0]]
            for k in ("start_viewpoint", "first_goal_viewpoints", "second_goal_viewpoints")
        )
        assert task["first_end_regions"] == [task["start_region"]] and task["second_end_region"] != [
            task["start_region"]
        ]
        assert near not in g.shortest_path(g.ids[start], g.ids[far]) and near != start
        assert task["short_path_length"] == len(task["trajectories"][0]) < task["long_path_length"]
        a, b = task["instruction"].split(" . ")[0] + " .", task["instruction"].split(" . ")[1]
        assert a in instructions and b in instructions
    assert len(implicit_house(house, ImplicitParams(cap=2), seed=3, scope="seen").records) == 2
    assert implicit_house(house, ImplicitParams(cap=2), seed=3, scope="seen").records == first.records[:2]


def test_implicit_dedupe_drops_repeats():
    _, house = implicit_fixture()
    plain = implicit_house(house, ImplicitParams(), seed=1, scope="s")
    dedup = implicit_house(house, ImplicitParams(dedupe=True), seed=1, scope="s")
    keys = [(house.items[k].start, house.items[k].heading, *members) for k, members, *_ in dedup.records]
    assert len(set(keys)) == len(keys)
    plain_keys = [(house.items[k].start, house.items[k].heading, *members) for k, members, *_ in plain.records]
    assert len(set(plain_keys)) < len(plain_keys) and dedup.removed["duplicate"] > 0


def test_leg_tables_equal_the_batched_teacher_on_real_graphs(real_root):
    from vnla_tools.io.connectivity import parse_connectivity
    from vnla_tools.nav.teacher import teacher_trajectories_batch

    rng = np.random.default_rng(0)
    for scan in ("17DRP5sb8fy", "2azQ1b91cZZ"):
        g = parse_connectivity(real_root / "connectivity" / f"{scan}_connectivity.json")
        nodes = np.flatnonzero(g.is_node)
        legs = HouseLegs(g, rng.choice(nodes, 20, replace=False))
        hops = hop_counts(g)
        for a, b in rng.choice(nodes, (40, 2)):
            assert hops[a, b] == len(g.path_indices(int(a), int(b))) - 1
        m = 120
        s = rng.choice(nodes, m)
        h = rng.uniform(-7, 7, m)
        g1, g2 = rng.choice(legs.goals, m), rng.choice(legs.goals, m)
        ref = teacher_trajectories_batch(
            {scan: g}, [scan] * m, [g.ids[x] for x in s], h, [[[g.ids[a]], [g.ids[b]]] for a, b in zip(g1, g2)]
        )
        st = start_states(g, s, h)
        for k in range(m):
            sl1, sl2 = legs.slots([g1[k]]), legs.slots([g2[k]])
            legs.ensure(np.concatenate([sl1, sl2]))
            a1, mid = legs.actions(int(sl1[0]), int(st[k]))
            a2, _ = legs.actions(int(sl2[0]), mid)
            assert a1 + a2 == ref[k][0]


def test_window_rule_and_noroom_region_name_default():
    assert window_for("explicit", 4, None, None) == Window(20, 100, 1)
    assert window_for("implicit", 2, False, (12, 40)) == Window(12, 40, 1)
    with pytest.raises(Exception, match="invalid action window"):
        window_for("explicit", 2, None, (30, 10))
    g = line_graph(40)
    raw = [item(g, 1, 0, [5]), item(g, 2, 8, [12])]
    for r in raw:
        del r["end_region_name"]
    house = group_houses(raw, {g.scan: g}, "noroom.json")[0]
    task = explicit_tasks(house, [(0, 1)])[0]
    assert task["first_end_region_name"] == "" and task["second_end_region_name"] == ""
