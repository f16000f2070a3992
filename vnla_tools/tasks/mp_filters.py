"""Re-check multi-priority task files against every generation filter, from the graphs alone.

:func:`check_mp_tasks` is a ``vnla validate`` checker: for every ``<root>/mp/<folder>/`` file it
recomputes, per task and goal combination, the stored shortest paths, the path check of each leg
(filters 1, 2), the teacher trajectory and its action window (filter 3) and, for implicit tasks,
the same-room rule, check 4 (no goal on a stored shortest path it must avoid), check 5 (the stored
order strictly shorter than every order not starting at the start-room goal) and the stored
``short_path_length`` / ``long_path_length`` (best and worst order). Parameters (window rule, subtasks) come from
the folder's ``manifest.json`` when present, else from the folder name and the defaults. Every
violation is reported, located by file and task.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import NavGraph, parse_connectivity
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.jsonfile import read_json
from vnla_tools.io.tasks import parse_task_json
from vnla_tools.nav.teacher import teacher_trajectories_batch
from vnla_tools.tasks.mp_common import Window, window_for
from vnla_tools.tasks.mp_implicit import goal_on_path, visit_orders
from vnla_tools.tasks.mp_legs import hop_counts
from vnla_tools.validate import Problem

MP_FILE_PREFIXES = ("asknav_", "noroom_")


def folder_settings(folder: Path) -> tuple[str, int, Window]:
    """(generator type, subtasks, window) of an ``mp/<folder>``: its manifest, else name and defaults."""
    manifest = folder / "manifest.json"
    options: dict = {}
    if manifest.exists():
        options = read_json(manifest, "multi-priority manifest").get("options", {})
    name, _, count = folder.name.partition("_")
    task_type = options.get("task_type", name)
    if task_type not in ("explicit", "implicit", "noroom"):
        raise DataError("cannot tell the multi-priority type of this folder (explicit, implicit, noroom)", path=folder)
    n_subtasks = int(options.get("n_subtasks", count or 2))
    bounds = options.get("window")
    window = window_for(
        task_type, n_subtasks, options.get("window_counts_final_stop"), tuple(bounds) if bounds else None
    )
    return task_type, n_subtasks, window


def goal_lists(task: dict, n_subtasks: int) -> list[list[str]]:
    """Goal viewpoint ids of each subtask, in priority order (docs/reference/formats.md §5 keys or ``*_per_subtask``)."""
    if n_subtasks == 2:
        return [task["first_goal_viewpoints"], task["second_goal_viewpoints"]]
    return task["goal_viewpoints_per_subtask"]


def task_episodes(task: dict, task_type: str, n_subtasks: int) -> list[list[list[str]]]:
    """Ordered goal sets of the teacher rollouts a task needs: one per combination (+ implicit long)."""
    combos = [list(c) for c in itertools.product(*goal_lists(task, n_subtasks))]
    sets = [[[g] for g in combo] for combo in combos]
    if task_type == "implicit":  # every other visiting order (two subtasks: start -> far -> near)
        sets += [[[combo[i]] for i in order] for combo in combos for order in visit_orders(len(combo))[1:]]
    return sets


def task_violations(
    task: dict,
    task_type: str,
    n_subtasks: int,
    graph: NavGraph,
    hops: np.ndarray,
    rollouts: list[list[list[int]]],
    window: Window,
) -> list[str]:
    """Every filter the task breaks, given the teacher's rollouts of :func:`task_episodes`."""
    start = graph.index[task["start_viewpoint"]]
    goals = [[graph.index[vp] for vp in g] for g in goal_lists(task, n_subtasks)]
    combos = list(itertools.product(*goals))
    out: list[str] = []
    paths, trajectories = task.get("paths", []), task.get("trajectories", [])
    if len(paths) != len(combos) or len(trajectories) != len(combos):
        out.append(f"{len(paths)} paths / {len(trajectories)} trajectories for {len(combos)} goal combinations")
    for c, combo in enumerate(combos):
        prev, path = start, [start]
        for k, goal in enumerate(combo):
            count = int(hops[prev, goal])
            if count < 0:
                out.append(f"combination {c}: no path to the goal of subtask {k + 1}")
                break
            if count < 2:
                which = (
                    "start adjacent to a first goal (filter 1)"
                    if k == 0
                    else f"goal of subtask {k} adjacent to a goal of subtask {k + 1} (filter 2)"
                )
                out.append(f"combination {c}: {which}: shortest path has {count + 1} node(s)")
            path += graph.path_indices(prev, goal)[1:]
            prev = goal
        else:
            actions = rollouts[c]
            if c < len(paths) and paths[c] != [graph.ids[v] for v in path]:
                out.append(f"combination {c}: stored path differs from the shortest paths through the goals")
            if c < len(trajectories) and trajectories[c] != actions:
                out.append(
                    f"combination {c}: stored trajectory differs from the teacher's ({len(trajectories[c])} vs {len(actions)} actions)"
                )
            if not window.valid(np.array([len(actions)]))[0] or sum(1 for a in actions if a == [0, 0, 0]) != n_subtasks:
                out.append(
                    f"combination {c}: {len(actions)} teacher actions, outside the window {window.lo}..{window.hi} "
                    f"(filter 3, counted len - {window.offset})"
                )
    if task_type == "implicit" and not out:
        out += _implicit_violations(task, graph, start, goals, rollouts)
    return out


def _implicit_violations(task: dict, graph: NavGraph, start: int, goals: list[list[int]], rollouts: list) -> list[str]:
    """Same-room rule, check 4, check 5 and the stored lengths (docs/reference/datasets.md §4)."""
    out = []
    if any(len(g) != 1 for g in goals):
        return ["implicit subtasks must have exactly one goal each"]
    n = len(goals)
    region = task.get("start_region")
    if n == 2:
        regions = [task.get("first_end_regions"), task.get("second_end_region")]
    else:
        regions = list(task.get("end_regions_per_subtask") or [None] * n)
    if regions[0] != [region]:
        out.append(f"first goal's region {regions[0]} is not the start region {region}")
    for k, found in enumerate(regions[1:], start=2):
        if region in (found or []):
            out.append(f"{'second goal' if n == 2 else f'goal of subtask {k}'} lies in the start region {region}")
    goal = np.array([[g[0] for g in goals]], dtype=np.int64)
    if goal_on_path(graph.next_hop, np.array([start]), goal)[0]:
        out.append(
            "first goal lies on the shortest path from the start to the second goal (check 4)"
            if n == 2
            else "a goal lies on the shortest path from the start to another goal or between two others (check 4)"
        )
    lengths = [len(r) for r in rollouts]
    n_first = len(lengths) // n
    short, long, other = lengths[0], max(lengths), min(lengths[n_first:])
    if short > min(lengths[:n_first]):
        out.append(f"the stored order takes {short} actions, another start-room-first order {min(lengths[:n_first])}")
    if short >= other:
        out.append(
            f"start->near->far takes {short} actions, not fewer than start->far->near's {other} (check 5)"
            if n == 2
            else f"the stored order takes {short} actions, not fewer than {other} of an order starting elsewhere (check 5)"
        )
    if task.get("short_path_length") != short or task.get("long_path_length") != long:
        out.append(
            f"short/long_path_length {task.get('short_path_length')}/{task.get('long_path_length')} "
            f"differ from the teacher's {short}/{long}"
        )
    return out


def file_violations(
    path: Path, task_type: str, n_subtasks: int, window: Window, graphs: dict[str, NavGraph], root: DataRoot
) -> list[tuple[int, str]]:
    """(task index, message) for every violation in one multi-priority file.

    Trajectories are recomputed by :func:`vnla_tools.nav.teacher.teacher_trajectories_batch` (one
    batch per house), independently of the generator's leg tables.
    """
    items = parse_task_json(path)
    found: list[tuple[int, str]] = []
    by_scan: dict[str, list[tuple[int, list]]] = {}
    for index, task in enumerate(items):
        problem = _shape_problem(task, n_subtasks)
        scan = task.get("scan") if isinstance(task, dict) else None
        if problem is None and scan not in graphs:
            conn = root.connectivity_file(str(scan))
            if isinstance(scan, str) and conn.exists():
                graphs[scan] = parse_connectivity(conn, scan)
            else:
                problem = f"unknown scan '{scan}'"
        if problem is None:
            graph = graphs[str(scan)]
            ids = [task["start_viewpoint"], *_all_goals(task, n_subtasks)]
            missing = [vp for vp in ids if vp not in graph.index]
            if missing:
                problem = f"unknown viewpoint '{missing[0]}' in scan {scan}"
        if problem is not None:
            found.append((index, problem))
            continue
        by_scan.setdefault(str(scan), []).append((index, task_episodes(task, task_type, n_subtasks)))
    ids = [task.get("instr_id") for task in items if isinstance(task, dict)]
    if len(set(ids)) != len(ids):
        found.append((0, "instr_id values are not unique"))
    for scan, entries in by_scan.items():
        graph = graphs[scan]
        episodes = [(items[i], sets) for i, all_sets in entries for sets in all_sets]
        rollouts = teacher_trajectories_batch(
            {scan: graph},
            [scan] * len(episodes),
            [t["start_viewpoint"] for t, _ in episodes],
            np.array([float(t["initial_heading"]) for t, _ in episodes]),
            [sets for _, sets in episodes],
        )
        hops = hop_counts(graph)
        position = 0
        for i, all_sets in entries:
            mine = [actions for actions, _ in rollouts[position : position + len(all_sets)]]
            position += len(all_sets)
            found += [
                (i, message) for message in task_violations(items[i], task_type, n_subtasks, graph, hops, mine, window)
            ]
    return sorted(found)


def _shape_problem(task, n_subtasks: int) -> str | None:
    if not isinstance(task, dict):
        return "expected a JSON object"
    try:
        goals = goal_lists(task, n_subtasks)
        float(task["initial_heading"])
        if not isinstance(task["start_viewpoint"], str):
            return "start_viewpoint must be a string"
    except (KeyError, TypeError, ValueError) as exc:
        return f"missing or malformed key {exc}"
    if not isinstance(goals, list) or len(goals) != n_subtasks or not all(isinstance(g, list) and g for g in goals):
        return f"expected {n_subtasks} non-empty goal lists"
    return None


def _all_goals(task: dict, n_subtasks: int) -> Sequence[str]:
    try:
        return [vp for goals in goal_lists(task, n_subtasks) for vp in goals]
    except (KeyError, TypeError):
        return []


def check_mp_tasks(root: DataRoot) -> list[Problem]:
    """``vnla validate`` checker: every task of every ``mp/*/`` file against every filter."""
    mp = root.path / "mp"
    if not mp.is_dir():
        return []
    problems: list[Problem] = []
    graphs: dict[str, NavGraph] = {}
    for folder in sorted(p for p in mp.iterdir() if p.is_dir()):
        try:
            task_type, n_subtasks, window = folder_settings(folder)
        except DataError as exc:
            problems.append(Problem.from_error(exc, folder))
            continue
        for path in sorted(folder.glob("*.json*")):
            if not path.name.startswith(MP_FILE_PREFIXES) or not path.name.endswith((".json", ".json.gz")):
                continue
            rel = str(path.relative_to(root.path))
            try:
                found = file_violations(path, task_type, n_subtasks, window, graphs, root)
            except DataError as exc:
                problems.append(Problem.from_error(exc, rel))
                continue
            problems += [Problem(rel, f"task {index}", f"multi-priority filter: {message}") for index, message in found]
    return problems
