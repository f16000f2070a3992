"""VNLA's agent action space and its mapping to simulator actions (docs/reference/simulator.md §4)."""

from __future__ import annotations

import numpy as np

from vnla_tools.errors import DataError
from vnla_tools.nav.sim import BatchSimulator
from vnla_tools.nav.teacher import TURN_LIMIT, nearest_goals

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


def forward_actions(sim: BatchSimulator, goals: np.ndarray, guard_empty: bool = True) -> np.ndarray:
    """Simulator triples [B, 3] for the agent's ``forward`` (docs/reference/simulator.md §4 reinterpretation).

    Moves to the next viewpoint on the shortest path to the nearest goal when it is in the list
    within +-30 deg of heading and reachable in elevation from the current view; otherwise (also
    at the goal) to candidate 1, the one closest to the view centre. With no candidate at all,
    ``guard_empty`` (the MP code's guard) turns forward into the no-op (0, 0, 0); without it the
    triple stays (1, 0, 0), which the simulator rejects as the original code would.
    """
    _, nxt, _ = nearest_goals(sim, goals)
    rows = np.arange(sim.batch_size)
    match = sim.nav_ix == nxt[:, None]
    match[:, 0] = False
    i = match.argmax(axis=1)
    rel_h = sim.nav_rel_heading[rows, i].astype(np.float64)
    rel_e = sim.nav_rel_elevation[rows, i].astype(np.float64)
    level = sim.view_index // 12
    ok = (
        match.any(axis=1)
        & (np.abs(rel_h) <= TURN_LIMIT)
        & ~((rel_e > TURN_LIMIT) & (level < 2))
        & ~((rel_e < -TURN_LIMIT) & (level > 0))
    )
    out = np.zeros((sim.batch_size, 3), dtype=np.int64)
    out[:, 0] = np.where(ok, i, 1)
    if guard_empty:
        out[sim.nav_count <= 1, 0] = 0
    return out


def agent_to_sim(
    sim: BatchSimulator, agent_actions: np.ndarray, goals: np.ndarray, guard_empty: bool = True
) -> np.ndarray:
    """Simulator triples [B, 3] for agent nav actions [B] (indices above), forward reinterpreted."""
    agent_actions = np.asarray(agent_actions, dtype=np.intp)
    if agent_actions.shape != (sim.batch_size,):
        raise DataError(
            f"agent actions must have shape ({sim.batch_size},), got {agent_actions.shape}", field="actions"
        )
    bad = np.flatnonzero((agent_actions < 0) | (agent_actions >= len(NAV_ACTIONS)))
    if len(bad):
        raise DataError(f"episode {int(bad[0])}: unknown agent action {int(agent_actions[bad[0]])}", field="actions")
    triples = SIM_TRIPLES[agent_actions]
    forward = agent_actions == FORWARD
    if forward.any():
        triples[forward] = forward_actions(sim, goals, guard_empty)[forward]
    return triples


def sim_to_agent(
    triples: np.ndarray, ended: np.ndarray | None = None, stop_action: int | np.ndarray = END
) -> np.ndarray:
    """Agent nav actions [B] for simulator triples [B, 3] (docs/reference/oracles.md §1 mapping).

    dh > 0 right, dh < 0 left, de > 0 up, de < 0 down, index > 0 forward; a stop becomes
    ``stop_action`` (``<end>``; per episode e.g. ``<ignore>`` or ``<first_goal>`` in MP modes), and
    ``<ignore>`` where ``ended`` is set.
    """
    t = np.asarray(triples)
    if t.ndim != 2 or t.shape[1] != 3:
        raise DataError(f"simulator triples must have shape (B, 3), got {t.shape}", field="actions")
    stop = np.broadcast_to(np.asarray(stop_action, dtype=np.int64), (len(t),))
    if ended is not None:
        stop = np.where(np.asarray(ended, dtype=bool), IGNORE, stop)
    index, dh, de = t[:, 0], t[:, 1], t[:, 2]
    return np.select(
        [dh > 0, dh < 0, de > 0, de < 0, index > 0], [RIGHT, LEFT, UP, DOWN, FORWARD], default=stop
    ).astype(np.int64)
