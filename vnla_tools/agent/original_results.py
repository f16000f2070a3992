"""Results files written by the original VNLA code (and the MP fork) -> ``episodes.parquet`` + ``metrics.json``.

A results file (docs/reference/formats.md §9) is a JSON list (optionally gzipped) of ``{instr_id, trajectory:
[[viewpoint, heading, elevation], ...], agent_nav, agent_ask, teacher_ask, teacher_ask_reason,
...}``; only ``instr_id`` and ``trajectory`` are required. Executed actions come from
``agent_nav`` (the simulator triples) where present, else from the trajectory's poses; help
requests are the steps with ``agent_ask`` true. Every results item must match one task of the
task file and every task must have one item; each trajectory must start at its task's start and
step only along graph edges.
"""

from __future__ import annotations

import gzip
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vnla_tools.agent.config import AgentConfig
from vnla_tools.agent.data import AgentData, file_sha256
from vnla_tools.agent.evaluator import episode_row, episodes_frame, write_results
from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.metrics import check_trajectory_edges
from vnla_tools.nav.actions import DOWN, END, FORWARD, LEFT, RIGHT, UP

SIM_TO_AGENT = {(0, -1, 0): LEFT, (0, 1, 0): RIGHT, (0, 0, 1): UP, (0, 0, -1): DOWN, (0, 0, 0): END}


def read_results(path: Path) -> list[dict[str, Any]]:
    """The items of a results file (``.json`` or ``.json.gz``), each a dict with ``instr_id`` and ``trajectory``."""
    try:
        opener = gzip.open if path.suffix == ".gz" else open
        with opener(path, "rt") as handle:
            items = json.load(handle)
    except FileNotFoundError:
        raise DataError("results file not found", path=path) from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"not a JSON results file ({exc})", path=path) from None
    if not isinstance(items, list):
        raise DataError("a results file is a JSON list of episodes", path=path)
    for n, item in enumerate(items):
        if not isinstance(item, dict) or "instr_id" not in item or "trajectory" not in item:
            raise DataError(f"item {n} lacks instr_id or trajectory", path=path, field=f"[{n}]")
    return items


def _agent_actions(item: dict[str, Any], where: str) -> list[int]:
    """Executed agent actions: from ``agent_nav`` triples, else from the pose changes of the trajectory."""
    nav = item.get("agent_nav")
    if nav is not None:
        out = []
        for t, triple in enumerate(nav):
            key = tuple(int(x) for x in triple)
            if key[0] >= 1 and key[1:] == (0, 0):
                out.append(FORWARD)
            elif key in SIM_TO_AGENT:
                out.append(SIM_TO_AGENT[key])
            else:
                raise DataError(
                    f"{where}: agent_nav[{t}] = {list(triple)} is not a simulator action", field="agent_nav"
                )
        return out
    traj = item["trajectory"]
    out = []
    for (v0, h0, e0), (v1, h1, e1) in zip(traj[:-1], traj[1:]):
        turn = math.remainder(float(h1) - float(h0), 2 * math.pi)
        if v1 != v0:
            out.append(FORWARD)
        elif float(e1) > float(e0):
            out.append(UP)
        elif float(e1) < float(e0):
            out.append(DOWN)
        elif abs(turn) > 1e-6:
            out.append(RIGHT if turn > 0 else LEFT)
        else:
            out.append(END)
    return out


def _record(item: dict[str, Any], where: str, time_budget: int) -> dict[str, Any]:
    steps = len(item["trajectory"]) - 1
    actions = _agent_actions(item, where)
    if len(actions) != steps:
        raise DataError(f"{where}: {len(actions)} actions for {steps} trajectory steps", field="agent_nav")
    ask = [bool(a) and int(a) == 1 for a in item.get("agent_ask", [])]
    if ask and len(ask) != steps:
        raise DataError(f"{where}: {len(ask)} agent_ask entries for {steps} trajectory steps", field="agent_ask")
    reasons = item.get("teacher_ask_reason") or [""] * steps
    asked = [t for t, a in enumerate(ask) if a]
    return {
        "actions": actions,
        "ask_steps": asked,
        "ask_reasons": [str(reasons[t]) for t in asked],
        "time_budget": time_budget,
        "ask_budget": -1,  # not in a results file
    }


def ask_stats(items: Sequence[dict[str, Any]]) -> dict[str, float]:
    """What the original printed about asking: queries per episode, agent and teacher ask ratios per step."""
    steps = sum(len(i.get("agent_ask", [])) for i in items)
    agent = [sum(1 for a in i.get("agent_ask", []) if int(a) == 1) for i in items]
    out = {
        "queries_per_ep": float(np.mean(agent)) if items else math.nan,
        "agent_ratio": sum(agent) / steps if steps else math.nan,
    }
    if all("teacher_ask" in i for i in items):
        teacher = sum(1 for i in items for a in i["teacher_ask"] if int(a) == 1)
        out["teacher_ratio"] = teacher / steps if steps else math.nan
    return out


def score_results(
    results: Path,
    tasks_file: Path,
    root: DataRoot,
    out_dir: Path,
    split: str | None = None,
    seed: int = 0,
    radius: float | None = None,
    policy: str = "original",
) -> dict[str, Any]:
    """Score an original results file against its task file; write ``episodes.parquet`` + ``metrics.json``."""
    results, tasks_file = Path(results), Path(tasks_file)
    items = read_results(results)
    split = split or tasks_file.stem.split("_", 1)[-1]
    config = AgentConfig() if radius is None else AgentConfig().replace(success_radius=radius)
    scoring = config.scoring()
    data = AgentData(root, config, {split: tasks_file})
    tasks = {t.instr_id: t for t in data.tasks(split)}
    seen: dict[str, int] = {}
    for n, item in enumerate(items):
        iid = str(item["instr_id"])
        if iid in seen:
            raise DataError(f"item {n}: instr_id {iid} repeats item {seen[iid]}", path=results, field="instr_id")
        if iid not in tasks:
            raise DataError(f"item {n}: instr_id {iid} is not a task of {tasks_file}", path=results, field="instr_id")
        seen[iid] = n
    missing = [iid for iid in tasks if iid not in seen]
    if missing:
        raise DataError(
            f"{len(missing)} tasks of {tasks_file} have no results item (first: {missing[0]})",
            path=results,
            field="instr_id",
        )
    data.load_scans([split])
    has_train = root.task_file(config.data.task_kind, "train").exists()  # evaluation time budgets need the train split
    ordered = [tasks[str(item["instr_id"])] for item in items]
    budgets = data.time_budgets(ordered, "eval") if has_train else [-1] * len(ordered)
    rows = []
    for n, (item, task, budget) in enumerate(zip(items, ordered, budgets)):
        where = f"{results}: item {n} (instr_id {task.instr_id})"
        traj = item["trajectory"]
        if not traj:
            raise DataError(f"{where}: empty trajectory, no start", field="trajectory")
        graph = data.graphs[task.scan]
        first = traj[0][0] if isinstance(traj[0], (list, tuple)) and traj[0] else None
        if first != task.start_viewpoint:
            raise DataError(
                f"{where}: trajectory starts at {first}, the task starts at {task.start_viewpoint}", field="trajectory"
            )
        unknown = [p[0] for p in traj if p[0] not in graph.index]
        if unknown:
            raise DataError(f"{where}: viewpoint {unknown[0]} is not in scan {task.scan}", field="trajectory")
        ix = [graph.index[p[0]] for p in traj]
        a, b = np.array(ix[:-1], dtype=np.int64), np.array(ix[1:], dtype=np.int64)
        bad = np.flatnonzero((a != b) & ~graph.adjacency[a, b])
        if len(bad):
            t = int(bad[0])
            raise DataError(
                f"{where}: step {t} {traj[t][0]} -> {traj[t + 1][0]} is not an edge of scan {task.scan}",
                field="trajectory",
            )
        rows.append(episode_row(data, task, ix, _record(item, where, budget), split, seed, policy, scoring))
    check_trajectory_edges(episodes_frame(rows), data.graphs)
    info = {
        "split": split,
        "policy": policy,
        "results_file": str(results),
        "results_sha256": file_sha256(results),
        "tasks_file": str(tasks_file),
        "original_ask_stats": ask_stats(items),
    }
    return write_results(rows, Path(out_dir), scoring, info)
