"""Task items -> agent episodes, and the time and help budgets (docs/reference/oracles.md §5).

An :class:`AgentTask` is one episode: original AskNav/NoRoom items expand to one per
instruction (``instr_id = "<path_id>_<j>"``); transformed originals (``goal_viewpoints``) and
multi-priority items (recognised by
``first_goal_viewpoints``) are one episode each. Goals are a list of ordered goal sets, one
per subtask (one set for original tasks).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from vnla_tools.errors import DataError
from vnla_tools.io.tasks import read_tasks


@dataclass(frozen=True)
class AgentTask:
    """One episode's task: start pose, instruction, subtask goal sets and budget key."""

    instr_id: str
    scan: str
    start_viewpoint: str
    heading: float
    instruction: str
    goal_sets: tuple[tuple[str, ...], ...]
    traj_lengths: tuple[int, ...]
    budget_key: tuple[str, ...]
    task_type: str
    extra: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)


def _task_type(item: dict[str, Any], kind: str) -> str:
    if "first_goal_viewpoints" not in item:
        return kind
    if "long_path_length" in item:
        return "implicit"
    return "noroom_mp" if kind == "noroom" or not item.get("first_end_region_name") else "explicit"


def transformed_task(
    item: dict[str, Any],
    goal_sets: tuple[tuple[str, ...], ...],
    lengths: tuple[int, ...],
    budget_key: tuple[str, ...],
    task_type: str,
    extra: dict[str, Any] | None = None,
) -> AgentTask:
    """An episode from an item in the transformed layout (``instr_id``, ``start_viewpoint``, ``initial_heading``, ``instruction``)."""
    return AgentTask(
        instr_id=str(item["instr_id"]),
        scan=item["scan"],
        start_viewpoint=item["start_viewpoint"],
        heading=float(item["initial_heading"]),
        instruction=item["instruction"],
        goal_sets=goal_sets,
        traj_lengths=lengths,
        budget_key=budget_key,
        task_type=task_type,
        extra=extra or {},
    )


def subtask_goal_sets(item: dict[str, Any]) -> tuple[tuple[str, ...], ...]:
    """Ordered goal sets of a multi-priority item (two-subtask keys or ``goal_viewpoints_per_subtask``)."""
    if "goal_viewpoints_per_subtask" in item:
        return tuple(tuple(g) for g in item["goal_viewpoints_per_subtask"])
    return (tuple(item["first_goal_viewpoints"]), tuple(item["second_goal_viewpoints"]))


def n_subtask_task(item: dict[str, Any], kind: str = "asknav") -> AgentTask:
    """An :class:`AgentTask` from an N-subtask item (``*_per_subtask`` keys).

    Task type ``implicit`` for an item with ``long_path_length`` (its teacher lengths in ``extra``),
    else ``explicit`` (``noroom_mp`` for kind ``noroom`` or empty room names); time-budget key =
    (start room, room of each subtask) or, for NoRoom, (start room, object of each subtask) —
    docs/reference/oracles.md §5's MP keys extended to N.
    """
    rooms = list(item["end_region_name_per_subtask"])
    implicit = "long_path_length" in item
    roomless = not implicit and (kind == "noroom" or not all(rooms))
    key = (item["start_region_name"], *(item["object_name_per_subtask"] if roomless else rooms))
    lengths = tuple(len(t) for t in item.get("trajectories", []))
    task_type = "implicit" if implicit else "noroom_mp" if roomless else "explicit"
    extra: dict[str, Any] = {k: item[k] for k in ("short_path_length", "long_path_length") if k in item}
    return transformed_task(item, subtask_goal_sets(item), lengths, tuple(key), task_type, extra)


def tasks_from_items(items: Sequence[dict[str, Any]], kind: str = "asknav") -> list[AgentTask]:
    """Expand validated task items (``read_tasks``) into episodes; ``kind`` names original tasks."""
    out: list[AgentTask] = []
    key_room = "object_name" if kind == "noroom" else "end_region_name"
    for item in items:
        if "goal_viewpoints_per_subtask" in item:  # N-subtask multi-priority item
            out.append(n_subtask_task(item, kind))
            continue
        lengths = tuple(len(t) for t in item.get("trajectories", []))
        if "first_goal_viewpoints" in item:
            ttype = _task_type(item, kind)
            key: tuple[str, ...]
            if ttype != "noroom_mp":
                key = (item["start_region_name"], item["first_end_region_name"], item["second_end_region_name"])
            else:
                key = (item["start_region_name"], item["first_object_name"], item["second_object_name"])
            extra: dict[str, Any] = {k: item[k] for k in ("short_path_length", "long_path_length") if k in item}
            goal_sets = (tuple(item["first_goal_viewpoints"]), tuple(item["second_goal_viewpoints"]))
            out.append(transformed_task(item, goal_sets, lengths, key, ttype, extra))
            continue
        key = (item["start_region_name"], item[key_room])
        if "goal_viewpoints" in item:  # transformed original (docs/reference/formats.md §4)
            out.append(transformed_task(item, (tuple(item["goal_viewpoints"]),), lengths, key, kind))
            continue
        goals = tuple(path[-1] for path in item["paths"])
        for j, text in enumerate(item["instructions"]):
            out.append(
                AgentTask(
                    instr_id=f"{item['path_id']}_{j}",
                    scan=item["scan"],
                    start_viewpoint=item["paths"][0][0],
                    heading=float(item["heading"]),
                    instruction=text,
                    goal_sets=(goals,),
                    traj_lengths=lengths,
                    budget_key=key,
                    task_type=kind,
                )
            )
    ids = [t.instr_id for t in out]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise DataError(f"duplicate task id '{dup}'", field="instr_id")
    return out


def load_tasks(path: str | Path, kind: str = "asknav") -> list[AgentTask]:
    """Read and expand one task file (original or multi-priority)."""
    return tasks_from_items(read_tasks(path), kind)


def py_round(x: float) -> int:
    """Python's round-half-to-even, as the original code rounds budgets."""
    return int(round(x))


def train_time_budget(task: AgentTask, max_episode_length: int) -> int:
    """Training budget: min(max_episode_length, round(mean length of the item's trajectories))."""
    if not task.traj_lengths:
        return max_episode_length
    return min(max_episode_length, py_round(float(np.mean(task.traj_lengths))))


def eval_time_budget_table(train_tasks: Sequence[AgentTask], max_episode_length: int) -> dict[tuple[str, ...], float]:
    """B[key] = min(max_len, mean + 1.95·SEM) over all training trajectory lengths with that key.

    Every episode counts its item's trajectories. SEM uses the sample std (ddof 1); a key with
    a single trajectory gets its mean (the original crashes).
    """
    lengths: dict[tuple[str, ...], list[int]] = defaultdict(list)
    for task in train_tasks:
        lengths[task.budget_key].extend(task.traj_lengths)
    table: dict[tuple[str, ...], float] = {}
    for key, values in lengths.items():
        arr = np.asarray(values, dtype=np.float64)
        sem = float(np.std(arr, ddof=1) / math.sqrt(len(arr))) if len(arr) > 1 else 0.0
        table[key] = min(float(max_episode_length), float(arr.mean()) + 1.95 * sem)
    return table


def eval_time_budget(task: AgentTask, table: dict[tuple[str, ...], float], max_episode_length: int) -> int:
    """Evaluation budget: min(max_len, round(B[key])); keys unseen in training get max_len."""
    if task.budget_key not in table:
        return max_episode_length
    return min(max_episode_length, py_round(table[task.budget_key]))


class UniformDraws(Protocol):
    """A source of U(0, 1) draws: ``numpy.random.Generator`` or a stand-in with the same ``random(n)``."""

    def random(self, size: int, /) -> Any: ...


def help_budgets(
    traj_len: np.ndarray, query_ratio: float, n_subgoal_steps: int, rng: UniformDraws, max_ask_budget: int
) -> np.ndarray:
    """max_queries = ⌊q⌋ + [U < q − ⌊q⌋], q = query_ratio·traj_len/k, one U per episode from ``rng``."""
    q = query_ratio * np.asarray(traj_len, dtype=np.float64) / n_subgoal_steps
    base = np.floor(q)
    u = rng.random(len(q))
    budget = (base + (u < q - base)).astype(np.int64)
    if (budget >= max_ask_budget).any():
        raise DataError(
            f"help budget {int(budget.max())} does not fit the budget embedding (max_ask_budget {max_ask_budget})",
            field="max_ask_budget",
        )
    return budget
