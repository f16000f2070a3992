"""Batched VNLA environment: tasks + simulator + feature store -> observations, oracles, budgets.

One :class:`EpisodeBatch` holds the state of B episodes rolled out together (docs/reference/simulator.md §5):
the simulator, the subtask goal sets, the time and help budgets, the current instruction of
every episode (with the advisor's subgoal prefixed after a help request), the pending advisor
actions, the ``ended`` flags and the per-episode records. Every per-step operation (teacher
targets, ask rules, forward reinterpretation, subtask switching) is vectorised over the batch.

Multi-priority handling (docs/reference/oracles.md §6) works for any number of subtasks: ``goals`` is
[B, S, G] and ``subtask`` [B] points at the current goal set; after every step an episode standing
exactly on a goal of a non-final subtask switches to the next one. Any-order episodes (implicit
tasks with three or more subtasks, :func:`vnla_tools.agent.multipriority.any_order`) keep their
goal sets as a visiting plan, the stored best order at first: rows before ``subtask`` are reached,
the rest are the goals not yet reached. Standing exactly on a goal of a later row also counts: that
row moves into the current slot and the remaining rows are re-ordered by the shortest total graph
distance from there (ties keep the earlier plan).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from vnla_tools.agent.advisor import lookahead, sim_to_agent
from vnla_tools.agent.ask_teacher import AskThresholds, ask_teacher
from vnla_tools.agent.config import AgentConfig
from vnla_tools.agent.multipriority import any_order
from vnla_tools.agent.tasks import AgentTask, help_budgets
from vnla_tools.agent.verbalize import verbalize
from vnla_tools.nav.actions import END, FIRST_GOAL, IGNORE, agent_to_sim
from vnla_tools.nav.sim import BatchSimulator
from vnla_tools.nav.teacher import next_actions


@dataclass
class EnvSettings:
    """The environment-side config values (docs/reference/oracles.md §2-§6, docs/reference/simulator.md §5)."""

    max_episode_length: int = 25
    query_ratio: float = 0.4
    n_subgoal_steps: int = 4
    max_ask_budget: int = 20
    advisor: str = "verbal_hard"
    compat_phrases: bool = False
    ended_agents: str = "step"
    first_goal: str = "intent"
    mp_lookahead: str = "copy"
    ask_rules: str = "all"
    thresholds: AskThresholds = field(default_factory=AskThresholds)

    @classmethod
    def from_config(cls, config: AgentConfig) -> EnvSettings:
        compat = (
            config.episode.verbal_hard_repeats == "drop"
            if config.episode.advisor == "verbal_hard"
            else config.episode.verbal_easy_empty == "keep"
        )
        return cls(
            max_episode_length=config.episode.max_episode_length,
            query_ratio=config.episode.query_ratio,
            n_subgoal_steps=config.episode.n_subgoal_steps,
            max_ask_budget=config.episode.max_ask_budget,
            advisor=config.episode.advisor,
            compat_phrases=compat,
            ended_agents=config.episode.ended_agents,
            first_goal=config.episode.first_goal,
            mp_lookahead=config.episode.mp_lookahead,
            ask_rules=config.asking.ask_rules,
            thresholds=AskThresholds(
                config.asking.deviate_threshold, config.asking.uncertain_threshold, config.asking.unmoved_threshold
            ),
        )


class EpisodeBatch:
    """State of B episodes rolled out together (see module docstring)."""

    def __init__(
        self,
        sim: BatchSimulator,
        features: Any,
        tasks: Sequence[AgentTask],
        time_budgets: np.ndarray,
        settings: EnvSettings,
        rng: np.random.Generator,
    ) -> None:
        self.tasks = list(tasks)
        self.settings = settings
        self.features_store = features
        b = len(self.tasks)
        self.size = b
        self.rows = np.arange(b)
        sim.new_episodes([t.scan for t in tasks], [t.start_viewpoint for t in tasks], [t.heading for t in tasks])
        self.sim = sim
        self.scans = [t.scan for t in tasks]
        graphs = sim.tables.graphs
        n_sub = max(len(t.goal_sets) for t in tasks)
        n_goal = max(len(g) for t in tasks for g in t.goal_sets)
        self.goals = np.full((b, n_sub, n_goal), -1, dtype=np.intp)
        for row, task in enumerate(tasks):
            graph = graphs[task.scan]
            for s, goal_set in enumerate(task.goal_sets):
                self.goals[row, s, : len(goal_set)] = [graph.ix(v) for v in goal_set]
        self.n_subtasks = np.array([len(t.goal_sets) for t in tasks], dtype=np.intp)
        self.any_order = np.array([any_order(t) for t in tasks], dtype=bool)
        self.subtask = np.zeros(b, dtype=np.intp)
        self.init_viewpoint = sim.viewpoint_ix.copy()
        self.path_nodes = self._start_paths(graphs)
        self.traj_len = np.asarray(time_budgets, dtype=np.int64)
        self.ask_budget = help_budgets(
            self.traj_len, settings.query_ratio, settings.n_subgoal_steps, rng, settings.max_ask_budget
        )
        self.queries_unused = self.ask_budget.copy()
        self.random_ask_plan = np.zeros((b, int(self.traj_len.max())), dtype=bool)
        self._rng = rng
        self.original = [t.instruction for t in tasks]
        self.instructions = list(self.original)
        self.ended = np.zeros(b, dtype=bool)
        self.time_step = 0
        k = settings.n_subgoal_steps
        self.advice = np.full((b, k), IGNORE, dtype=np.int64)
        self.advice_len = np.zeros(b, dtype=np.int64)
        self.advice_pos = np.full(b, k, dtype=np.int64)
        self.unmoved_run = np.ones(b, dtype=np.int64)
        self.switched = np.zeros(b, dtype=bool)
        self.trajectory: list[list[int]] = [[int(v)] for v in sim.viewpoint_ix]
        self.actions: list[list[int]] = [[] for _ in range(b)]
        self.ask_steps: list[list[int]] = [[] for _ in range(b)]
        self.ask_reasons: list[list[str]] = [[] for _ in range(b)]
        self.subgoals: list[list[str | None]] = [[] for _ in range(b)]
        self._switch_subtasks()

    def _start_paths(self, graphs: dict) -> np.ndarray:
        """Shortest path node lists episode start -> every goal, padded [B, S, G, P] (-1)."""
        paths: dict[tuple[int, int, int], list[int]] = {}
        for row in range(self.size):
            graph = graphs[self.scans[row]]
            start = int(self.init_viewpoint[row])
            for s in range(self.goals.shape[1]):
                for g in range(self.goals.shape[2]):
                    goal = int(self.goals[row, s, g])
                    if goal >= 0:
                        paths[row, s, g] = graph.path_indices(start, goal)
        width = max(len(p) for p in paths.values())
        out = np.full(self.goals.shape + (width,), -1, dtype=np.intp)
        for (row, s, g), nodes in paths.items():
            out[row, s, g, : len(nodes)] = nodes
        return out

    def draw_random_asks(self) -> None:
        """``random_ask``: ask at max_queries time steps drawn without replacement from range(traj_len)."""
        for row in range(self.size):
            n = int(self.traj_len[row])
            steps = self._rng.choice(n, size=min(int(self.ask_budget[row]), n), replace=False)
            self.random_ask_plan[row, steps] = True

    # --- observations ----------------------------------------------------------------------

    def current_goals(self) -> np.ndarray:
        """[B, G] viewpoint_ix of the current subtask's goals (-1 padded)."""
        return self._current_goals

    def features(self) -> np.ndarray:
        """Image feature of every episode's current view, float32 [B, D]."""
        store = self.features_store
        if hasattr(store, "features_at"):  # a dense table in simulator order (AgentData)
            return store.features_at(self.sim.global_ix, self.sim.view_index)
        return store.features(self.scans, self.sim.viewpoint_ix, self.sim.view_index)

    def feature_tensor(self, device: torch.device) -> torch.Tensor:
        """:meth:`features` as a float32 tensor on ``device`` (one device-side index for a device-resident table)."""
        store = self.features_store
        if hasattr(store, "tensor_at"):  # accel.DeviceFeatures
            return store.tensor_at(self.sim.global_ix, self.sim.view_index)
        return torch.from_numpy(self.features()).to(device, non_blocking=True)

    def _distances_to(self, local: np.ndarray) -> np.ndarray:
        """Graph distance from each current viewpoint to local viewpoint indices [B, ...] (-1 -> inf)."""
        t = self.sim.tables
        base = t.pair_base[self.sim.global_ix].reshape((-1,) + (1,) * (local.ndim - 1))
        return np.where(local >= 0, t.distances_flat[base + np.maximum(local, 0)], np.inf)

    def goal_distances(self) -> np.ndarray:
        """[B, G] distance to every current goal (inf for padding)."""
        return self._distances_to(self.current_goals())

    def at_goal(self) -> np.ndarray:
        return (self.current_goals() == self.sim.viewpoint_ix[:, None]).any(axis=1)

    def deviation(self) -> np.ndarray:
        """Distance from the viewpoint to the shortest path episode start -> (current goal nearest to it)."""
        near = np.argmin(self.goal_distances(), axis=1)
        nodes = self.path_nodes[self.rows, self.subtask, near]
        return self._distances_to(nodes).min(axis=1)

    # --- oracles ---------------------------------------------------------------------------

    def nav_targets(self) -> np.ndarray:
        """Teacher's agent action for every episode (docs/reference/oracles.md §1, §6), ``<ignore>`` where no loss applies."""
        target = sim_to_agent(next_actions(self.sim, self.current_goals()))
        stop = target == END
        non_final = self.subtask < self.n_subtasks - 1
        target[stop & non_final] = FIRST_GOAL if self.settings.first_goal == "intent" else IGNORE
        if self.settings.first_goal == "intent":
            target[self.switched] = FIRST_GOAL
        target[stop & self.ended] = IGNORE
        if self.settings.ended_agents == "freeze":
            target[self.ended] = IGNORE
        return target

    def ask_targets(self, nav_dist: np.ndarray, forward_class: int) -> tuple[np.ndarray, np.ndarray]:
        """Asking-teacher targets and reason indices given the tentative nav distribution [B, K]."""
        return ask_teacher(
            self.queries_unused,
            self.at_goal(),
            nav_dist,
            forward_class,
            self.deviation(),
            self.unmoved_run,
            self.traj_len,
            self.time_step,
            self.ended,
            self.settings.thresholds,
            self.settings.ask_rules,
        )

    def request_help(self, asked: np.ndarray, reasons: Sequence[str] | None = None) -> np.ndarray:
        """Serve help requests: advisor look-ahead, subgoal prefixed to the end-goal, budget −1.

        With ``mp_lookahead: compat`` an asking episode takes over the subtask its look-ahead ended
        on (the multi-priority code's look-ahead switches the agent's goals when it passes a goal).
        Returns the rows whose instruction changed (to re-encode).
        """
        asked = np.asarray(asked, bool) & ~self.ended
        rows = np.flatnonzero(asked)
        if not len(rows):
            return rows
        actions, lengths, final = lookahead(
            self.sim,
            self.goals,
            self.subtask,
            self.n_subtasks,
            asked,
            self.settings.n_subgoal_steps,
            self.settings.first_goal,
        )
        if self.settings.mp_lookahead == "compat" and (final != self.subtask).any():
            self.subtask = final
            self._current_goals = self.goals[self.rows, self.subtask]
        self.advice[rows] = actions[rows]
        self.advice_len[rows] = lengths[rows]
        self.advice_pos[rows] = 0
        self.queries_unused[rows] -= 1
        for r in rows.tolist():
            text = verbalize(actions[r, : lengths[r]].tolist(), self.settings.advisor, self.settings.compat_phrases)
            self.instructions[r] = f"{text} . {self.original[r]}"
            self.ask_steps[r].append(self.time_step)
            if reasons is not None:
                self.ask_reasons[r].append(reasons[r])
            self.subgoals[r].append(text)
        return rows

    def force(self, actions: np.ndarray) -> np.ndarray:
        """Replace actions by pending advisor actions (training forcing, ≤ k steps after a request)."""
        pending = self.advice_pos < self.advice_len
        out = np.asarray(actions, dtype=np.int64).copy()
        rows = np.flatnonzero(pending)
        out[rows] = self.advice[rows, self.advice_pos[rows]]
        self.advice_pos[rows] += 1
        return out

    # --- stepping --------------------------------------------------------------------------

    def step(self, actions: np.ndarray) -> None:
        """Execute agent actions [B] (forward reinterpreted), record, update ``ended`` and subtasks."""
        actions = np.asarray(actions, dtype=np.int64)
        triples = agent_to_sim(self.sim, actions, self.current_goals())
        if self.settings.ended_agents == "freeze":
            triples[self.ended] = 0
        before = self.sim.viewpoint_ix.copy()
        self.sim.make_actions(triples)
        live = np.flatnonzero(~self.ended)
        after = self.sim.viewpoint_ix
        for r in live.tolist():
            self.trajectory[r].append(int(after[r]))
            self.actions[r].append(int(actions[r]))
        moved = after != before
        self.unmoved_run = np.where(self.ended, self.unmoved_run, np.where(moved, 1, self.unmoved_run + 1))
        self.ended |= (actions == END) | (self.time_step >= self.traj_len - 1)
        self.time_step += 1
        self._switch_subtasks()

    def _switch_subtasks(self) -> None:
        """Move to the next goal set where the viewpoint is exactly a goal of a non-final subtask
        (any-order episodes: of any goal set not reached yet, see the module docstring)."""
        non_final = self.subtask < self.n_subtasks - 1
        self._current_goals = self.goals[self.rows, self.subtask]
        self.switched = non_final & self.at_goal()
        if self.any_order.any():
            self._reach_out_of_order(non_final & ~self.switched & self.any_order)
        if self.switched.any():
            self.subtask = self.subtask + self.switched
            self._current_goals = self.goals[self.rows, self.subtask]

    def _reach_out_of_order(self, rows: np.ndarray) -> None:
        """For ``rows`` standing exactly on a goal of a later goal set: bring that set into the current
        slot, re-plan the rest from here and mark the row switched."""
        here = self.sim.viewpoint_ix
        slots = np.arange(self.goals.shape[1])
        later = (slots[None, :] > self.subtask[:, None]) & (slots[None, :] < self.n_subtasks[:, None])
        on = (self.goals == here[:, None, None]).any(axis=2) & later & rows[:, None]
        graphs = self.sim.tables.graphs
        for r in np.flatnonzero(on.any(axis=1)).tolist():
            current, reached = int(self.subtask[r]), int(np.argmax(on[r]))
            plan = list(range(self.goals.shape[1]))
            plan[current], plan[reached] = reached, current
            rest = plan[current + 1 : int(self.n_subtasks[r])]
            distances = graphs[self.scans[r]].distances
            best = min(itertools.permutations(rest), key=lambda order: self._plan_length(distances, r, reached, order))
            plan[current + 1 : int(self.n_subtasks[r])] = best
            self.goals[r] = self.goals[r, plan]
            self.path_nodes[r] = self.path_nodes[r, plan]
            self.switched[r] = True

    def _plan_length(self, distances: np.ndarray, row: int, start_slot: int, order: Sequence[int]) -> float:
        """Shortest graph distance from goal set ``start_slot`` through the goal sets ``order`` (nearest members)."""
        goals = self.goals[row]
        frontier = goals[start_slot][goals[start_slot] >= 0]
        cost = np.zeros(len(frontier))
        for slot in order:
            members = goals[slot][goals[slot] >= 0]
            cost = (cost[:, None] + distances[np.ix_(frontier, members)]).min(axis=0)
            frontier = members
        return float(cost.min())

    @property
    def done(self) -> bool:
        return bool(self.ended.all()) or self.time_step >= int(self.traj_len.max())
