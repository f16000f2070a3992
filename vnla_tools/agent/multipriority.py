"""Multi-priority agent support (docs/reference/oracles.md §6, docs/reference/model_training.md §3/§6, docs/reference/formats.md §5).

The multi-priority oracle itself lives in the batched environment (``env.EpisodeBatch``: goals
as ordered goal sets, switch on exact arrival, ``<first_goal>`` target on the arrival
observation, advisor look-ahead across a switch); this module holds what is specific to the
multi-priority *data* and *runs*:

- where a config's task files are (``mp_tasks``: ``explicit``, ``implicit``, ``noroom``,
  ``explicit_3``, ``implicit_3``, ... = the folder ``<root>/mp/<mp_tasks>/`` that ``vnla gen-mp`` wrote, files
  ``asknav_<split>.json`` or, for NoRoom, ``noroom_<split>.json``);
- the vocabulary words the instructions add (``first``, ``then``);
- the validation score a multi-priority run selects on (``both_succeed_rate``);
- per-episode subtask completion (in priority order; in any order for implicit tasks with three or more subtasks);
- mixed original + multi-priority training sets (``mix_original``, the fork's ``combine_datasets.py``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vnla_tools.agent.tasks import AgentTask
from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.tasks import resolve_task_file
from vnla_tools.metrics import MetricOptions, any_order_completion_steps, ordered_completion_steps

MP_TOKENS = ("first", "then")
_MP_FOLDER = re.compile(r"^(explicit|implicit|noroom)(_([3-9]|[1-9][0-9]+))?$")


def check_mp_tasks(value: Any) -> None:
    """``mp_tasks`` must be None or a gen-mp folder name (``explicit``, ``implicit``, ``noroom``, ``explicit_3``, ``implicit_3``...)."""
    if value is None:
        return
    if not isinstance(value, str) or not _MP_FOLDER.match(value):
        raise DataError(
            f"mp_tasks '{value}' is not explicit, implicit, noroom or explicit_N / implicit_N / noroom_N (N >= 3)",
            field="mp_tasks",
        )


def mp_task_file(root: DataRoot, folder: str, split: str, tasks_dir: str | Path | None = None) -> Path:
    """Task file of ``split`` for a multi-priority config whose ``mp_tasks`` is ``folder`` (in ``tasks_dir``
    instead of ``<root>/mp/<folder>``).

    NoRoom-MP has test splits only (docs/reference/datasets.md §5); its ``train`` split — read only for the
    evaluation time-budget table — is the explicit folder's training file (with the same number of
    subtasks), whose keys never match NoRoom-MP keys, so every NoRoom-MP budget is
    max_episode_length (the spec's fallback for keys absent from training).
    """
    prefix = "noroom" if folder.startswith("noroom") else "asknav"
    base = Path(tasks_dir) if tasks_dir is not None else root.mp_dir(folder)
    path = resolve_task_file(base / f"{prefix}_{split}.json")
    if split == "train" and prefix == "noroom" and not path.exists():
        return resolve_task_file(root.mp_dir(folder.replace("noroom", "explicit", 1)) / f"asknav_{split}.json")
    return path


def file_task_kind(path: str | Path, default: str) -> str:
    """Task kind of a task file: ``noroom`` for a ``noroom_<split>.json`` file (original or NoRoom-MP,
    whatever the config's ``task_kind``, so an AskNav-trained model can be evaluated on it), else ``default``."""
    return "noroom" if Path(path).name.startswith("noroom_") else default


def selection_score(metrics: dict[str, Any]) -> float:
    """The validation score a run selects on: ``success_rate`` (original tasks), ``both_succeed_rate``
    (multi-priority, docs/reference/model_training.md §6) or ``original_success_rate`` (a mixed file without MP items)."""
    for key in ("success_rate", "both_succeed_rate", "original_success_rate"):
        if metrics.get(key) is not None:
            return float(metrics[key])
    return float("nan")


def any_order(task: AgentTask) -> bool:
    """Whether the agent may complete a task's subtasks in any order: implicit tasks with three or more subtasks.

    Two-subtask implicit tasks keep the dissertation's oracle (near goal, then far goal) and their
    completion in priority order, so their runs are those of the original setup.
    """
    return task.task_type == "implicit" and len(task.goal_sets) > 2


def ordered_completion(goal_dists: Sequence[Sequence[float]], scoring: MetricOptions) -> list[int]:
    """Step at which each subtask was completed in priority order, -1 where it was not.

    ``goal_dists`` [S][T+1]: distance from p_t to subtask s's nearest goal. The rule is the
    metrics' ``progress`` rule, :func:`vnla_tools.metrics.ordered_completion_steps`.
    """
    done = ordered_completion_steps(scoring.within(np.asarray(goal_dists, dtype=np.float64)))
    return done + [-1] * (len(goal_dists) - len(done))


def subtask_completion(task: AgentTask, goal_dists: Sequence[Sequence[float]], scoring: MetricOptions) -> list[int]:
    """Step at which each subtask was completed, -1 where it was not: in any order for :func:`any_order`
    tasks (:func:`vnla_tools.metrics.any_order_completion_steps`), else in priority order."""
    if any_order(task):
        return any_order_completion_steps(scoring.within(np.asarray(goal_dists, dtype=np.float64)))
    return ordered_completion(goal_dists, scoring)


def mix_training_tasks(
    mp_tasks: Sequence[Any], original: Sequence[Any], ratio: float, total: int, seed: int
) -> list[Any]:
    """A training set with a fraction ``ratio`` of original episodes, the rest multi-priority ones.

    ``int(total · ratio)`` original and ``total`` minus that multi-priority episodes, each drawn
    without replacement, then shuffled together (the fork's ``combine_datasets.py`` on episodes).
    ``total`` 0 takes the largest set both inputs can fill at that ratio.
    """
    if not 0.0 < ratio < 1.0:
        raise DataError(f"mix_original {ratio} is not strictly between 0 and 1", field="mix_original")
    if total <= 0:
        total = int(min(len(mp_tasks) / (1.0 - ratio), len(original) / ratio))
    n_original = int(total * ratio)
    n_mp = total - n_original
    if n_original > len(original) or n_mp > len(mp_tasks):
        raise DataError(
            f"mix_total {total} at mix_original {ratio} needs {n_original} original and {n_mp} "
            f"multi-priority training episodes; the files hold {len(original)} and {len(mp_tasks)}",
            field="mix_total",
        )
    rng = np.random.default_rng(seed)
    picked = [original[i] for i in np.sort(rng.choice(len(original), n_original, replace=False))]
    picked += [mp_tasks[i] for i in np.sort(rng.choice(len(mp_tasks), n_mp, replace=False))]
    return [picked[i] for i in rng.permutation(len(picked))]
