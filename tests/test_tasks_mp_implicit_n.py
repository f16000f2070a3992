"""Implicit tasks with N subtasks: the generalised checks 4 and 5 fire on tiny houses built for them.

Expected lengths come from the reference teacher (:func:`teacher_trajectory_ordered`), one order at
a time; star-shaped houses keep every goal off the paths between the others.
"""

from __future__ import annotations

import itertools
import math
import random

import numpy as np
from mp_helpers import item, line_graph, teacher_length
from nav_helpers import make_graph

from vnla_tools.tasks import mp_implicit
from vnla_tools.tasks.mp_common import CODE_REASON, NOT_SHORTER, ON_PATH, HouseContext, group_houses, window_for
from vnla_tools.tasks.mp_implicit import _draw, visit_orders

NORTH, SOUTH = 0.0, math.pi


def star(directions: list[float], length: int, spacing: float = 2.0):
    """Hub 0 at the origin and per direction (degrees clockwise from +y) a chain of ``length`` viewpoints.

    Arm a holds viewpoints 1 + a * length ... (a + 1) * length, the last one its end.
    """
    positions, edges = [[0.0, 0.0, 1.5]], []
    for degrees in directions:
        prev = 0
        for k in range(1, length + 1):
            angle = math.radians(degrees)
            positions.append([spacing * k * math.sin(angle), spacing * k * math.cos(angle), 1.5])
            edges.append((prev, len(positions) - 1))
            prev = len(positions) - 1
    return make_graph(positions, edges, scan="star", ids=[f"star{k:03d}" for k in range(len(positions))], height=1.5)


def check(graph, start: int, heading: float, goals: list[int]):
    """(reason or None, reference order as viewpoints, short, long) of one candidate; goals[0] = the start-room goal."""
    items = [item(graph, 1, start, [goals[0]], heading=heading)]
    items += [item(graph, 2 + k, start, [g], heading=heading) for k, g in enumerate(goals)]
    house = group_houses(items, {graph.scan: graph}, "tiny.json")[0]
    window = window_for("implicit", len(goals), None, None)
    members = np.array([list(range(1, len(goals) + 1))])
    code, order, short, long = mp_implicit.evaluate(
        HouseContext(house), np.array([start]), np.array([heading]), members, window
    )
    return CODE_REASON.get(int(code[0])), [goals[i] for i in order[0]], int(short[0]), int(long[0])


def order_lengths(graph, start: int, heading: float, goals: list[int]) -> dict[tuple[int, ...], int]:
    return {o: teacher_length(graph, start, heading, list(o)) for o in itertools.permutations(goals)}


def test_visit_orders_put_the_start_room_goal_first():
    orders = visit_orders(3)
    assert [tuple(o) for o in orders] == list(itertools.permutations(range(3)))
    assert (orders[:2, 0] == 0).all() and (orders[2:, 0] != 0).all()
    assert visit_orders(2).tolist() == [[0, 1], [1, 0]]


def test_three_goal_task_takes_the_best_order_and_stores_best_and_worst_lengths():
    g = star([180, 270, 90, 0], 3)  # arms S 1..3, W 4..6, E 7..9, N 10..12
    goals = [12, 6, 9]  # start-room goal N end, then W and E ends
    reason, order, short, long = check(g, 3, NORTH, goals)
    lengths = order_lengths(g, 3, NORTH, goals)
    assert reason is None
    assert short == min(lengths.values()) == lengths[tuple(order)] < long == max(lengths.values())
    assert order[0] == 12 and order == [12, 6, 9]  # N-first orders tie: the first in draw order


def test_start_room_goal_on_the_way_to_another_goal_is_rejected():
    g = star([180, 270, 90, 0], 3)
    assert check(g, 3, NORTH, [1, 6, 9])[0] == ON_PATH  # viewpoint 1 lies on start 3 -> W end 6
    assert check(g, 3, NORTH, [12, 6, 9])[0] is None


def test_goal_between_two_other_goals_is_rejected():
    g = star([180, 270, 90, 0], 3)
    # W middle 5 lies on the path N end 12 -> W end 6; nothing lies on a path from the start
    assert check(g, 3, NORTH, [12, 5, 6])[0] == ON_PATH
    assert check(g, 3, NORTH, [12, 6, 5])[0] == ON_PATH
    # with two subtasks there is no pair of other goals: the same N end and W end pass check 4
    assert check(g, 3, NORTH, [12, 6])[0] is None


def test_tied_best_orders_are_rejected():
    g = star([180, 270, 90], 4)  # arms S 1..4, W 5..8, E 9..12; start next to the hub, facing it
    lengths = order_lengths(g, 1, NORTH, [8, 12, 4])
    best_w = min(v for o, v in lengths.items() if o[0] == 8)
    best_e = min(v for o, v in lengths.items() if o[0] == 12)
    assert best_w == best_e == min(lengths.values())  # mirror images: W first ties with E first
    assert check(g, 1, NORTH, [8, 12, 4])[0] == NOT_SHORTER
    # facing away from the hub the S end first is strictly best: the same goals pass
    reason, order, short, _ = check(g, 1, SOUTH, [4, 8, 12])
    assert reason is None and order[0] == 4
    assert short == min(order_lengths(g, 1, SOUTH, [4, 8, 12]).values())


def test_two_goal_tie_is_rejected():
    g = line_graph(20)
    assert teacher_length(g, 10, NORTH, [7, 13]) == teacher_length(g, 10, NORTH, [13, 7])  # best = worst
    assert check(g, 10, NORTH, [7, 13])[0] == NOT_SHORTER
    reason, order, short, long = check(g, 10, -math.pi / 2, [7, 13])  # facing the near goal
    assert reason is None and order == [7, 13]
    assert (short, long) == (teacher_length(g, 10, -math.pi / 2, [7, 13]), teacher_length(g, 10, -math.pi / 2, [13, 7]))


def test_three_subtask_draws():
    ends = {0: [3, 4, 5], 1: [7], 2: [8, 9]}
    regions = sorted(ends)
    a, b = random.Random(11), random.Random(11)
    seen = 0
    for _ in range(60):
        got = _draw(a, 3, ends[0], regions, ends, 0)
        members = [b.choice(ends[0])]
        for _ in range(2):
            r = b.choice(regions)
            if r == 0:
                members = []
                break
            members.append(b.choice(ends[r]))
        if not members:
            assert got == ((), ())
            continue
        seen += 1
        assert got == (tuple(members), tuple(b.sample(members, 3)))
    assert seen > 0
