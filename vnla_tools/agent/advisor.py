"""The advisor's look-ahead (docs/reference/oracles.md §2, §6): up to k teacher actions from the agent's pose.

The look-ahead runs on a private copy of the asking episodes' simulator state, so the agent's
pose never changes. :func:`lookahead` also returns the subtask the look-ahead ended on; the
environment hands it to the agent only under ``mp_lookahead: compat`` (the multi-priority code,
whose look-ahead edits the agent's own observation, so passing a goal switches the agent's
subtask before the agent gets there).
"""

from __future__ import annotations

import numpy as np

from vnla_tools.nav.actions import DOWN, END, FIRST_GOAL, FORWARD, IGNORE, LEFT, RIGHT, UP
from vnla_tools.nav.sim import BatchSimulator
from vnla_tools.nav.teacher import next_actions


def sim_to_agent(triples: np.ndarray) -> np.ndarray:
    """Simulator triples [B, 3] -> agent actions: Δh>0 right, Δh<0 left, Δe>0 up, Δe<0 down, move forward, else <end>."""
    t = np.asarray(triples)
    out = np.full(len(t), END, dtype=np.int64)
    out[t[:, 0] > 0] = FORWARD
    out[t[:, 2] < 0] = DOWN
    out[t[:, 2] > 0] = UP
    out[t[:, 1] < 0] = LEFT
    out[t[:, 1] > 0] = RIGHT
    return out


def advise(
    sim: BatchSimulator,
    goals: np.ndarray,
    subtask: np.ndarray,
    n_subtasks: np.ndarray,
    rows: np.ndarray,
    k: int = 4,
    first_goal: str = "intent",
) -> tuple[np.ndarray, np.ndarray]:
    """Advisor agent actions [B, k] (``<ignore>`` padded) and their counts [B] for the ``rows`` mask
    (:func:`lookahead` without the final subtasks)."""
    actions, lengths, _ = lookahead(sim, goals, subtask, n_subtasks, rows, k, first_goal)
    return actions, lengths


def lookahead(
    sim: BatchSimulator,
    goals: np.ndarray,
    subtask: np.ndarray,
    n_subtasks: np.ndarray,
    rows: np.ndarray,
    k: int = 4,
    first_goal: str = "intent",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Advisor actions [B, k], their counts [B] and the subtask [B] each look-ahead ended on
    (``subtask`` itself outside ``rows``).

    Repeats k times: teacher action -> mapped agent action appended -> executed. A stop appends
    ``<end>`` and ends the look-ahead; a stop on a goal of a non-final subtask appends the marker
    (``<first_goal>``, compat ``<ignore>``), switches the look-ahead to the next goal set, executes
    the no-op and continues.
    """
    b = len(subtask)
    out = np.full((b, k), IGNORE, dtype=np.int64)
    lengths = np.zeros(b, dtype=np.int64)
    final = np.asarray(subtask).copy()
    idx = np.flatnonzero(np.asarray(rows, bool))
    if not len(idx):
        return out, lengths, final
    look = sim.select(idx)
    goal_sets = goals[idx]
    sub = subtask[idx].copy()
    last = n_subtasks[idx] - 1
    active = np.ones(len(idx), dtype=bool)
    local = np.arange(len(idx))
    marker = FIRST_GOAL if first_goal == "intent" else IGNORE
    for step in range(k):
        triples = next_actions(look, goal_sets[local, sub])
        agent = sim_to_agent(triples)
        stop = agent == END
        switch = stop & (sub < last)
        agent[switch] = marker
        triples[~active] = 0
        live = np.flatnonzero(active)
        out[idx[live], step] = agent[live]
        lengths[idx[live]] += 1
        sub = sub + (switch & active)
        active &= ~(stop & ~switch)
        look.make_actions(triples)
        if not active.any():
            break
    final[idx] = sub
    return out, lengths, final
