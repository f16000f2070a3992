"""Teacher legs of one house as dense tables: every (viewpoint, view) state towards a goal at once.

The simulator state is (viewpoint, view index) and the navigation teacher's action depends only on
that state and the current goal set, so the teacher rollout towards a single goal ``g`` is a
function of the start state alone. :class:`HouseLegs` runs the batched simulator and teacher
(:func:`vnla_tools.nav.teacher.next_actions`) once per house and resolves, for every goal the
house needs and every one of its ``n * 36`` states, by array recurrences, the number of actions to
the stop (stop included), the state in which it stops and the action taken in every state. A multi-goal teacher
trajectory (docs/reference/datasets.md §2: one executed ``[0,0,0]`` at each goal-set switch, then the final stop)
is the concatenation of single-goal legs, each starting in the state where the previous one
stopped, so candidates are checked with array look-ups and only accepted tasks are replayed.

States are ``viewpoint_ix * 36 + view_index``. A state whose rollout never stops within
``MAX_ACTIONS`` is *incomplete* (length :data:`INCOMPLETE`): the generators' cap would cut it, and
the cut trajectory fails every window.
"""

from __future__ import annotations

import numpy as np

from vnla_tools.camera import ELEVATION_INCREMENT, HEADING_COUNT, HEADING_INCREMENT, NUM_VIEWS
from vnla_tools.io.connectivity import NavGraph
from vnla_tools.nav.sim import BatchSimulator, snap_heading_step
from vnla_tools.nav.teacher import MAX_ACTIONS, next_actions

INCOMPLETE = 1 << 20  # length of a rollout that hits the action cap; larger than any window
LEVEL_VIEW_OFFSET = HEADING_COUNT  # elevation 0 = level 1 -> view index heading_step + 12


def start_states(graph: NavGraph, viewpoints: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """States of fresh episodes at ``viewpoints`` (indices) with ``headings`` (radians), elevation 0."""
    views = snap_heading_step(np.asarray(headings, dtype=np.float64)) + LEVEL_VIEW_OFFSET
    return np.asarray(viewpoints, dtype=np.int64) * NUM_VIEWS + views


def hop_counts(graph: NavGraph) -> np.ndarray:
    """[n, n] number of edges on the stored shortest path a -> b (0 on the diagonal, -1 unreachable).

    ``len(shortest_path(a, b)) == hop_counts[a, b] + 1``, following the same ``next_hop`` table.
    """
    n = graph.num_viewpoints
    nh = graph.next_hop.astype(np.int64)
    reach = nh >= 0
    hops = np.full((n, n), -1, dtype=np.int32)
    np.fill_diagonal(hops, 0)
    cols = np.broadcast_to(np.arange(n), (n, n))
    todo = reach & (hops < 0)
    while todo.any():
        via = hops[np.where(todo, nh, 0), cols]
        ready = todo & (via >= 0)
        if not ready.any():
            break
        hops[ready] = via[ready] + 1
        todo &= ~ready
    return hops


class HouseLegs:
    """Lazily built per-goal teacher tables of one house (see the module docstring).

    With a single goal g, the teacher's action in state (v, view) depends on g only through the
    next viewpoint ``next_hop[v, g]`` (and whether v = g). So the simulator and teacher run ONCE
    per house on every (v, view, next hop n) -- with a representative goal whose next hop from v
    is n -- and each goal's table is then assembled by array gathers.

    ``length(goal_slots, states)`` and ``end_state(...)`` are vectorised look-ups; goals are
    addressed by a *slot* from :meth:`slots` so that tables of many goals sit in one array.
    """

    def __init__(self, graph: NavGraph, goals: np.ndarray) -> None:
        self.graph = graph
        self.goals = np.unique(np.asarray(goals, dtype=np.int64))
        size = graph.num_viewpoints * NUM_VIEWS
        self._len = np.zeros((len(self.goals), size), dtype=np.int32)
        self._end = np.zeros((len(self.goals), size), dtype=np.int64)
        self._next = np.zeros((len(self.goals), size), dtype=np.int64)
        self._action = np.zeros((len(self.goals), size, 3), dtype=np.int8)
        self._ready = np.zeros(len(self.goals), dtype=bool)
        self._next_lists: dict[int, list[int]] = {}
        self._pairs: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def slots(self, goals: np.ndarray) -> np.ndarray:
        """Table slot of each goal viewpoint index (every goal must have been declared)."""
        return np.searchsorted(self.goals, np.asarray(goals, dtype=np.int64))

    def ensure(self, slots: np.ndarray) -> None:
        """Build the tables of the given goal slots that are not built yet."""
        for slot in np.unique(slots):
            if not self._ready[slot]:
                self._build(int(slot))

    def _pair_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pair index [n, n] of (v, next hop n), action [P, 36, 3], next state [P, 36]), built once."""
        if self._pairs is None:
            graph, n = self.graph, self.graph.num_viewpoints
            nh = graph.next_hop.astype(np.int64)
            valid = (nh >= 0) & (nh != np.arange(n)[:, None])
            pair_index = np.full((n, n), -1, dtype=np.int64)
            v, g = np.nonzero(valid)
            hop = nh[v, g]
            key = v * n + hop
            _, first = np.unique(key, return_index=True)  # a representative goal per (v, hop)
            pv, pg, ph = v[first], g[first], hop[first]
            pair_index[pv, ph] = np.arange(len(pv))
            sim = BatchSimulator({graph.scan: graph})
            vps = np.repeat(pv, NUM_VIEWS)
            views = np.tile(np.arange(NUM_VIEWS), len(pv))
            headings = (views % HEADING_COUNT) * HEADING_INCREMENT
            elevations = (views // HEADING_COUNT - 1) * ELEVATION_INCREMENT
            sim.new_episodes_ix(np.zeros(len(vps), dtype=np.intp), vps, headings, elevations)
            acts = next_actions(sim, np.repeat(pg, NUM_VIEWS)[:, None])
            sim.make_actions(acts)
            nxt = sim.viewpoint_ix.astype(np.int64) * NUM_VIEWS + sim.view_index
            self._pairs = (
                pair_index,
                acts.reshape(len(pv), NUM_VIEWS, 3).astype(np.int8),
                nxt.reshape(len(pv), NUM_VIEWS),
            )
        return self._pairs

    def _build(self, slot: int) -> None:
        graph, n = self.graph, self.graph.num_viewpoints
        pair_index, pair_action, pair_next = self._pair_tables()
        goal = int(self.goals[slot])
        size = n * NUM_VIEWS
        vs = np.flatnonzero(np.isfinite(graph.distances[:, goal]) & (np.arange(n) != goal))
        pairs = pair_index[vs, graph.next_hop[vs, goal]]
        states = (vs[:, None] * NUM_VIEWS + np.arange(NUM_VIEWS)).ravel()
        next_state = np.arange(size, dtype=np.int64)
        next_state[states] = pair_next[pairs].ravel()
        action = np.zeros((size, 3), dtype=np.int8)
        action[states] = pair_action[pairs].reshape(-1, 3)
        stop = np.zeros(size, dtype=bool)
        stop[goal * NUM_VIEWS : (goal + 1) * NUM_VIEWS] = True
        length, end = _resolve(next_state, stop)
        self._len[slot], self._end[slot], self._next[slot], self._action[slot] = length, end, next_state, action
        self._ready[slot] = True

    def length(self, slots: np.ndarray, states: np.ndarray) -> np.ndarray:
        """Actions (stop included) from each state to its goal; :data:`INCOMPLETE` if none."""
        return self._len[slots, states]

    def end_state(self, slots: np.ndarray, states: np.ndarray) -> np.ndarray:
        """State in which the rollout stops (meaningless where the length is INCOMPLETE)."""
        return self._end[slots, states]

    def actions(self, slot: int, state: int) -> tuple[list[list[int]], int]:
        """The teacher's actions from ``state`` to the stop at goal ``slot`` and the final state."""
        nxt = self._next_lists.get(slot)
        if nxt is None:
            nxt = self._next_lists[slot] = self._next[slot].tolist()
        visited = []
        for _ in range(int(self._len[slot, state])):
            visited.append(state)
            state = nxt[state]
        return self._action[slot, visited].tolist(), state


def _resolve(next_state: np.ndarray, stop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Length to the first stop (stop included) and the stop state, by pointer doubling.

    A stop state maps to itself; ``next_state`` of an unreachable state is itself and it is not a
    stop, so it resolves to INCOMPLETE, as do rollouts longer than MAX_ACTIONS or cycles.
    """
    size = len(next_state)
    # jump[s] = state after 2^k steps, dist[s] = actions taken in those steps (a stop absorbs).
    jump = np.where(stop, np.arange(size), next_state)
    dist = np.where(stop, 0, 1).astype(np.int64)
    steps = 1
    while steps < 2 * MAX_ACTIONS:
        dist = dist + dist[jump]
        jump = jump[jump]
        steps *= 2
    done = stop[jump]
    length = np.where(done & (dist + 1 <= MAX_ACTIONS), dist + 1, INCOMPLETE).astype(np.int32)
    return length, np.where(done, jump, -1)
