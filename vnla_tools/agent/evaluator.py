"""Rollouts under test conditions and their per-episode records (``episodes.parquet``) and metrics.

Every task of a split is visited exactly once per seed (docs/reference/model_training.md §6): the split is
shuffled, cut into batches, and the last partial batch is topped up from a reshuffle; the
top-up episodes are rolled out but not recorded.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import torch

from vnla_tools.agent.accel import flushed_denormals
from vnla_tools.agent.checkpoint import build_model, load_checkpoint
from vnla_tools.agent.com_module import detection_report
from vnla_tools.agent.config import DEFAULT_CONFIG, AgentConfig, config_names, load_config
from vnla_tools.agent.data import AgentData
from vnla_tools.agent.env import EnvSettings, EpisodeBatch
from vnla_tools.agent.multipriority import subtask_completion
from vnla_tools.agent.rollout import ASK_POLICIES, NAV_POLICIES, Rollout, RolloutMode
from vnla_tools.agent.tasks import AgentTask
from vnla_tools.agent.vocab import build_vocab, read_vocab, subgoal_vocab
from vnla_tools.episodes import EPISODE_COLUMNS, EPISODE_SCHEMA
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import atomic_output, write_json
from vnla_tools.io.connectivity import NavGraph
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.jsonfile import read_json
from vnla_tools.io.outputs import check_output_dir
from vnla_tools.io.tasks import parse_task_json, read_task_text
from vnla_tools.metrics import MetricOptions, check_trajectory_edges, jsonable, summarize, summarize_seeds

DEFAULT_SEEDS = (123, 435, 6757, 867, 983)


def visit_order(n: int, batch_size: int, rng: np.random.Generator) -> list[tuple[np.ndarray, int]]:
    """Batches (task indices, number recorded) visiting each of n tasks once, last batch topped up."""
    order = rng.permutation(n)
    out = []
    for start in range(0, n, batch_size):
        part = order[start : start + batch_size]
        recorded = len(part)
        if recorded < batch_size and n > batch_size:
            extra = rng.permutation(n)[: batch_size - recorded]
            part = np.concatenate([part, extra])
        out.append((part, recorded))
    return out


def _reference_path(graph: NavGraph, start: int, goal_sets: Sequence[Sequence[int]]) -> list[int]:
    """Teacher's shortest path through the subtasks in order (nearest goal of each set in turn)."""
    path = [start]
    for goals in goal_sets:
        here = path[-1]
        goal = min(goals, key=lambda g: (graph.distances[here, g], list(goals).index(g)))
        path.extend(graph.path_indices(here, goal)[1:])
    return path


def episode_row(
    data: AgentData,
    task: AgentTask,
    traj: Sequence[int],
    record: dict[str, Any],
    split: str,
    seed: int,
    policy: str,
    scoring: MetricOptions,
) -> dict[str, Any]:
    """The EPISODE_SCHEMA row of one episode: ``traj`` holds viewpoint indices (start first);
    ``record`` the ``actions``, ``ask_steps``, ``ask_reasons``, ``time_budget`` and ``ask_budget``;
    ``scoring`` decides ``subtask_completion``."""
    graph = data.graphs[task.scan]
    ids = graph.ids
    rooms, regions = data.rooms(task.scan)
    traj_arr = np.asarray(traj)
    goal_sets = [[graph.ix(v) for v in gs] for gs in task.goal_sets]
    goal_dists = [graph.distances[traj_arr][:, gs].min(axis=1).tolist() for gs in goal_sets]
    goal_rooms = []
    for gs in task.goal_sets:
        letters = {rooms.get(v, "") for v in gs}
        goal_rooms.append(letters.pop() if len(letters) == 1 else "")
    ref = _reference_path(graph, int(traj[0]), goal_sets)
    return {
        "task_id": task.instr_id,
        "scan": task.scan,
        "split": split,
        "seed": int(seed),
        "policy": policy,
        "task_type": task.task_type,
        "n_subtasks": len(task.goal_sets),
        "trajectory": [ids[v] for v in traj],
        "rooms": [rooms.get(ids[v], "") for v in traj],
        "regions": [int(regions.get(ids[v], -1)) for v in traj],
        "step_lengths": graph.distances[traj_arr[:-1], traj_arr[1:]].tolist(),
        "goal_viewpoints": [list(gs) for gs in task.goal_sets],
        "goal_dists": goal_dists,
        "goal_rooms": goal_rooms,
        "goal_regions": [sorted({int(regions.get(v, -1)) for v in gs}) for gs in task.goal_sets],
        "actions": [int(a) for a in record["actions"]],
        "ask_steps": [int(t) for t in record["ask_steps"]],
        "ask_reasons": [str(r) for r in record["ask_reasons"]],
        "time_budget": int(record["time_budget"]),
        "ask_budget": int(record["ask_budget"]),
        "reference_path": [ids[v] for v in ref],
        "reference_length": float(sum(graph.distances[a, b] for a, b in zip(ref[:-1], ref[1:]))),
        "reference_dists": graph.distances[traj_arr][:, ref].tolist(),
        "short_path_length": int(task.extra.get("short_path_length", -1)),
        "long_path_length": int(task.extra.get("long_path_length", -1)),
        "subtask_completion": subtask_completion(task, goal_dists, scoring),
    }


def episode_records(
    data: AgentData, batch: EpisodeBatch, recorded: int, split: str, seed: int, policy: str, scoring: MetricOptions
) -> list[dict[str, Any]]:
    """EPISODE_SCHEMA rows of the first ``recorded`` episodes of a finished batch (``scoring``: subtask completion)."""
    return [
        episode_row(
            data,
            batch.tasks[r],
            batch.trajectory[r],
            {
                "actions": batch.actions[r],
                "ask_steps": batch.ask_steps[r],
                "ask_reasons": batch.ask_reasons[r],
                "time_budget": batch.traj_len[r],
                "ask_budget": batch.ask_budget[r],
            },
            split,
            seed,
            policy,
            scoring,
        )
        for r in range(recorded)
    ]


def rollout_split(
    data: AgentData,
    rollout: Rollout,
    tasks: Sequence[AgentTask],
    split: str,
    seed: int,
    mode: RolloutMode,
    policy_name: str,
    batch_size: int,
    budget_rule: str = "eval",
    progress: Callable[[int], None] | None = None,
    scoring: MetricOptions | None = None,
) -> tuple[list[dict[str, Any]], float]:
    """Roll every task out once with generators seeded by ``seed``; (episode rows, mean loss).

    ``scoring`` (default: the config's) decides the rows' ``subtask_completion``.
    """
    scoring = scoring or data.config.scoring()
    settings = EnvSettings.from_config(data.config)
    order_rng = np.random.default_rng([seed, 0])
    env_rng = np.random.default_rng(seed)
    walk_rng = np.random.default_rng([seed, 1])
    gen = torch.Generator().manual_seed(seed)
    budgets = np.asarray(data.time_budgets(tasks, budget_rule))
    sim = data.simulator()
    rows: list[dict[str, Any]] = []
    losses = []
    for part, recorded in visit_order(len(tasks), batch_size, order_rng):
        features = data.features if rollout.model is not None else None  # reference policies see no images
        batch = EpisodeBatch(sim, features, [tasks[i] for i in part], budgets[part], settings, env_rng)
        with torch.no_grad():
            result = rollout(batch, mode, gen, walk_rng)
        if result.loss is not None:
            losses.append(float(result.loss) / data.config.episode.max_episode_length)
        rows.extend(episode_records(data, batch, recorded, split, seed, policy_name, scoring))
        if progress is not None:
            progress(recorded)
    return rows, float(np.mean(losses)) if losses else float("nan")


def episodes_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """Rows -> DataFrame with the EPISODE_SCHEMA columns in order."""
    return pd.DataFrame.from_records(rows, columns=list(EPISODE_COLUMNS))


def write_episodes(rows: list[dict[str, Any]], path: Path) -> None:
    """Write ``episodes.parquet`` atomically with the exact EPISODE_SCHEMA."""
    table = pa.Table.from_pylist(rows, schema=EPISODE_SCHEMA)
    with atomic_output(path) as tmp:
        pq.write_table(table, tmp)


def score(rows: list[dict[str, Any]], scoring: MetricOptions) -> dict[str, Any]:
    """Pooled metrics of some episode rows (metrics.summarize)."""
    return summarize(episodes_frame(rows), radius=scoring.radius, comparison=scoring.comparison)


def write_results(
    rows: list[dict[str, Any]], out_dir: Path, scoring: MetricOptions, info: dict[str, Any]
) -> dict[str, Any]:
    """``episodes.parquet`` + ``metrics.json`` in ``out_dir``: the spec's metric names at the top level
    (mean over seeds), and ``per_seed``, ``mean``, ``std`` and ``sem195`` (1.95·SEM) dicts."""
    out_dir.mkdir(parents=True, exist_ok=True)
    write_episodes(rows, out_dir / "episodes.parquet")
    metrics = summarize_seeds(episodes_frame(rows), radius=scoring.radius, comparison=scoring.comparison)
    metrics.update(metrics["mean"])  # top level: the mean over seeds of every metric
    metrics.update(info)
    metrics = jsonable(metrics)
    write_json(out_dir / "metrics.json", metrics)
    return metrics


def checkpoint_for(run_dir: Path, split: str, name: str | None = None) -> Path:
    """The checkpoint to test on ``split``: best_val_seen for *_seen, best_val_unseen for *_unseen, else best_combined; last if none."""
    folder = run_dir / "checkpoints"
    if name:
        return folder / f"{name}.pt"
    wanted = (
        "best_val_seen"
        if split.endswith("_seen")
        else "best_val_unseen"
        if split.endswith("_unseen")
        else "best_combined"
    )
    path = folder / f"{wanted}.pt"
    return path if path.exists() else folder / "last.pt"


@flushed_denormals()
def evaluate(
    root: DataRoot,
    config: AgentConfig,
    split: str = "test_seen",
    seeds: Sequence[int] = DEFAULT_SEEDS[:5],
    policy: str = "model",
    ask_policy: str | None = None,
    out_dir: Path | None = None,
    run_dir: Path | None = None,
    tasks_file: Path | None = None,
    checkpoint: str | None = None,
    device: str = "cpu",
    time_budget: str = "eval",
    progress: bool = True,
    comparison: str = MetricOptions.comparison,
) -> tuple[dict[str, Any], Path]:
    """Roll ``policy`` out on ``split`` (or ``tasks_file``) once per seed; write episodes.parquet and metrics.json.

    Success is ``distance <= success_radius`` (``comparison`` ``<``: strictly within, R2R's test).
    """
    from tqdm import tqdm

    if policy not in NAV_POLICIES:
        raise DataError(f"unknown policy '{policy}' (expected {', '.join(NAV_POLICIES)})", field="policy")
    scoring = config.scoring(comparison)
    ask_policy = ask_policy or ("learned" if policy == "model" else "none")
    if ask_policy not in ASK_POLICIES:
        raise DataError(f"unknown ask policy '{ask_policy}' (expected {', '.join(ASK_POLICIES)})", field="ask_policy")
    if out_dir is None:
        base = run_dir / "eval" if run_dir is not None else Path("runs") / "eval"
        out_dir = base / f"{split}_{policy}_{ask_policy}"
    check_output_dir(out_dir, what="evaluation output folder")
    data = AgentData(root, config, _task_files(split, tasks_file))
    data.load_scans([split])
    dev = torch.device(device)
    info: dict[str, Any] = {
        "split": split,
        "policy": policy,
        "ask_policy": ask_policy,
        "tasks_file": str(data.task_file(split)),
        "time_budget": time_budget,
    }
    if policy == "model":
        if run_dir is None:
            raise DataError("--policy model needs --run RUN_DIR", field="run")
        ckpt_path = checkpoint_for(run_dir, split, checkpoint)
        state = load_checkpoint(ckpt_path, dev)
        vocab = read_vocab(run_dir / "vocab.txt")
        model = build_model(config, len(vocab), config.training.seed, dev, root)
        model.load_state_dict(state["model"])
        model.eval()
        info.update(checkpoint=str(ckpt_path), checkpoint_iteration=int(state["iteration"]))
        info.update(
            detection_report(model, data, {t.scan for t in data.tasks(split)})
        )  # COM Output A vs labels in view
    else:
        model = None
        vocab = build_vocab([]).merged(subgoal_vocab(config.episode.advisor).tokens[3:])
    rollout = Rollout(model, vocab, config)
    tasks = data.tasks(split)
    mode = RolloutMode(policy, ask_policy)
    name = policy if policy != "model" else f"model:{ask_policy}"
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(tasks) * len(seeds), desc=f"evaluate {split}", disable=not progress, dynamic_ncols=True)
    start = time.perf_counter()
    for seed in seeds:
        seed_rows, _ = rollout_split(
            data,
            rollout,
            tasks,
            split,
            int(seed),
            mode,
            name,
            config.training.batch_size,
            time_budget,
            bar.update,
            scoring,
        )
        rows.extend(seed_rows)
    bar.close()
    check_trajectory_edges(episodes_frame(rows), data.graphs)  # every recorded step must be a graph edge
    info["wall_s"] = round(time.perf_counter() - start, 3)
    metrics = write_results(rows, Path(out_dir), scoring, info)
    return metrics, Path(out_dir)


def _task_files(split: str, tasks_file: Path | None) -> dict[str, Path] | None:
    """``--tasks FILE`` for ``split``; its sibling ``<kind>_train.json`` (if any) for the time-budget table."""
    if tasks_file is None:
        return None
    files = {split: Path(tasks_file)}
    prefix = Path(tasks_file).name.split("_", 1)[0]
    sibling = Path(tasks_file).with_name(f"{prefix}_train.json")
    if split != "train" and prefix in ("asknav", "noroom") and sibling.is_file():
        files["train"] = sibling
    return files


def first_task(path: Path) -> dict[str, Any]:
    """The first item of a task file, decoded without parsing the rest (task files reach hundreds of MB)."""
    text = read_task_text(path)
    start = text.find("[")
    decoder = json.JSONDecoder()
    try:
        position = start + 1
        while position < len(text) and text[position].isspace():
            position += 1
        item, _ = decoder.raw_decode(text, position)
    except ValueError:  # not a list of objects: the full parse names the problem and its place
        items = parse_task_json(path)
        return items[0] if items and isinstance(items[0], dict) else {}
    return item if isinstance(item, dict) else {}


def config_for_tasks(path: Path) -> tuple[str, str]:
    """(shipped config name, task type) fitting a task file: the CPU preset of its multi-priority type
    (episode length and nav head), ``cpu_default`` for original tasks."""
    item = first_task(Path(path))
    if "goal_viewpoints_per_subtask" in item:
        n = int(item.get("num_subtasks") or len(item["goal_viewpoints_per_subtask"]))
        rooms = item.get("end_region_name_per_subtask") or []
        if "long_path_length" in item:
            task_type = "implicit"
        elif rooms and all(rooms) and not Path(path).name.startswith("noroom_"):
            task_type = "explicit"
        else:
            task_type = "noroom"
        name = f"cpu_mp_{task_type}_{n}"
        if name not in config_names():
            raise DataError(f"no shipped config for {n}-subtask {task_type} tasks; choose one with --config", path=path)
        return name, f"{task_type} ({n} subtasks)"
    if "first_goal_viewpoints" in item:
        if "long_path_length" in item:
            return "cpu_mp_implicit", "implicit"
        if Path(path).name.startswith("noroom_") or not item.get("first_end_region_name"):
            return "cpu_mp_noroom", "noroom multi-priority"
        return "cpu_mp_explicit", "explicit"
    return DEFAULT_CONFIG, "original"


def evaluation_config(
    run_dir: Path | None, config_name: str | None, tasks_file: Path | None
) -> tuple[AgentConfig, list[str]]:
    """The config ``vnla evaluate`` uses, and notes for the user: the run's, the named one, else the CPU
    preset fitting ``tasks_file`` (:func:`config_for_tasks`), else ``cpu_default``; a warning when a
    given config is for another task family than the file (its episode length would not fit)."""
    notes: list[str] = []
    fitting, task_type = config_for_tasks(tasks_file) if tasks_file is not None else (DEFAULT_CONFIG, "original")
    if run_dir is not None:
        config = run_config(run_dir)
    elif config_name is None and tasks_file is not None:
        config = load_config(fitting)
        notes.append(
            f"note: {task_type} task file, using config {fitting} (episode length "
            f"{config.episode.max_episode_length}); --config to choose another"
        )
        return config, notes
    else:
        config = load_config(config_name)
    if tasks_file is not None and bool(load_config(fitting).mp.tasks) != bool(config.mp.tasks):
        family = "multi-priority" if config.mp.tasks else "original"
        notes.append(
            f"warning: {task_type} task file, but the config is for {family} tasks (episode length "
            f"{config.episode.max_episode_length}); {fitting} fits the file"
        )
    return config, notes


def run_config(run_dir: Path) -> AgentConfig:
    """The resolved config a run was trained with (``config.json`` of its folder).

    Keys added since the run was made take their defaults.
    """
    path = Path(run_dir) / "config.json"
    if not path.exists():
        raise DataError("not a run folder (no config.json)", path=run_dir)
    return AgentConfig.from_dict(read_json(path, "run config"), path)
