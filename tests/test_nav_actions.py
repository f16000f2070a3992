"""Agent action space on the simulator: forward reinterpretation and simulator -> agent mapping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_helpers import make_graph

from vnla_tools.errors import DataError
from vnla_tools.nav.actions import (
    DOWN,
    END,
    FIRST_GOAL,
    FORWARD,
    IGNORE,
    LEFT,
    RIGHT,
    START,
    UP,
    agent_to_sim,
    forward_actions,
    sim_to_agent,
)
from vnla_tools.nav.sim import BatchSimulator


def polar(deg: float, dist: float = 2.0, z: float = 0.0) -> tuple[float, float, float]:
    return (dist * math.sin(math.radians(deg)), dist * math.cos(math.radians(deg)), z)


@pytest.fixture()
def fan():
    # From p0 (origin): p1 2 deg left, p2 20 deg right, p3 35 deg right, p4 28 deg right and 42 deg up,
    # p5 behind; p6 is reached only through p3.
    positions = [(0, 0, 0), polar(-2), polar(20), polar(35), polar(28, 1.0, math.tan(math.radians(42))), polar(180)]
    positions.append(tuple(np.add(polar(35), polar(35))))
    graph = make_graph(positions, [(0, 1), (0, 2), (0, 3), (0, 4), (0, 5), (3, 6)])
    return BatchSimulator({"fan": graph})


def test_forward_goes_to_next_hop_or_falls_back_to_candidate_1(fan):
    fan.new_episodes(["fan"] * 6, ["p0"] * 6, [0.0] * 5 + [math.pi], [0, 0, 0, 0, 0.5, 0])
    assert [n[0] for n in fan.states()[0]["navigable"]] == ["p0", "p1", "p2", "p3", "p4"]
    goals = np.array([[2], [6], [0], [4], [4], [5]])
    out = forward_actions(fan, goals)
    # p2 at 20 deg: its index; p6 via p3 at 35 deg (> 30): candidate 1; at the goal: candidate 1;
    # p4 42 deg up while level: candidate 1, but while looking up (12 deg above the camera, sorted
    # second after p1): its index 2; facing p5: candidate 1.
    assert [n[0] for n in fan.states()[4]["navigable"]][:3] == ["p0", "p1", "p4"]
    assert out.tolist() == [[2, 0, 0], [1, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0], [1, 0, 0]]


def test_forward_with_no_candidate(fan):
    fan.new_episodes(["fan"], ["p0"], [math.pi / 2])
    assert fan.nav_count.tolist() == [1]
    assert forward_actions(fan, np.array([[5]])).tolist() == [[0, 0, 0]]
    unguarded = forward_actions(fan, np.array([[5]]), guard_empty=False)
    assert unguarded.tolist() == [[1, 0, 0]]
    with pytest.raises(DataError, match="episode 0"):
        fan.make_actions(unguarded)


def test_agent_to_sim_maps_every_action(fan):
    acts = np.array([LEFT, RIGHT, UP, DOWN, FORWARD, END, START, IGNORE, FIRST_GOAL])
    fan.new_episodes(["fan"] * 9, ["p0"] * 9, [0.0] * 9)
    goals = np.full((9, 1), 2)
    triples = agent_to_sim(fan, acts, goals)
    assert triples.tolist() == [[0, -1, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [2, 0, 0]] + [[0, 0, 0]] * 4
    with pytest.raises(DataError, match="episode 1: unknown agent action 9"):
        agent_to_sim(fan, np.array([0, 9, 0, 0, 0, 0, 0, 0, 0]), goals)


def test_sim_to_agent_mapping():
    triples = [[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [3, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]
    assert sim_to_agent(triples).tolist() == [RIGHT, LEFT, UP, DOWN, FORWARD, END, END, END]
    ended = [False, True, False, False, True, True, False, False]
    labels = sim_to_agent(triples, ended=ended, stop_action=np.array([END] * 6 + [FIRST_GOAL, IGNORE]))
    # Ended agents keep their nav target; only a stop becomes <ignore>.
    assert labels.tolist() == [RIGHT, LEFT, UP, DOWN, FORWARD, IGNORE, FIRST_GOAL, IGNORE]
