"""VNLA's agent action space and its mapping to simulator actions (simulator.md §4)."""

from __future__ import annotations

import numpy as np

LEFT, RIGHT, UP, DOWN, FORWARD, END, START, IGNORE, FIRST_GOAL = range(9)

NAV_ACTIONS = ("left", "right", "up", "down", "forward", "<end>", "<start>", "<ignore>", "<first_goal>")

# Simulator triple (navigable index, heading delta, elevation delta) of each agent action;
# forward's index 1 is replaced by the forward reinterpretation before it reaches the simulator.
SIM_TRIPLES = np.array(
    [(0, -1, 0), (0, 1, 0), (0, 0, 1), (0, 0, -1), (1, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0)],
    dtype=np.int64,
)

DONT_ASK, ASK, ASK_START, ASK_IGNORE = range(4)
ASK_ACTIONS = ("dont_ask", "ask", "<start>", "<ignore>")
