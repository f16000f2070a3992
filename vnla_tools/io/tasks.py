"""Task JSON files: original AskNav/NoRoom, transformed original, multi-priority (docs/reference/formats.md §4-5).

Three formats, each with a JSON Schema in ``data_specs/schemas/``:

- ``original`` (``asknav.schema.json``): ``path_id``, ``paths``, ``instructions``, ...; NoRoom too.
- ``transformed`` (``transformed.schema.json``): the original item as the multi-priority agent reads
  it (``instr_id``, ``instruction``, ``initial_heading``, ``start_viewpoint``, ``goal_viewpoints``).
- ``multipriority`` (``multipriority.schema.json``): explicit, implicit (adds ``short_path_length``
  and ``long_path_length``) and NoRoom-MP items.
- ``multipriority_n`` (``multipriority_n.schema.json``): the toolkit's N-subtask extension
  (``num_subtasks`` and ``*_per_subtask`` lists instead of ``first_*`` / ``second_*``).

:func:`read_tasks` checks the structure (schema); :func:`graph_problems` / :func:`check_tasks`
check an item list against the navigation graphs (scans, viewpoints, edges, goals, stops).
"""

from __future__ import annotations

import functools
import gzip
import itertools
import json
import re
import zlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fastjsonschema
import jsonschema

from vnla_tools.errors import DataError
from vnla_tools.io.atomic import write_json
from vnla_tools.io.connectivity import NavGraph
from vnla_tools.io.dataroot import TASK_SPLITS, DataRoot
from vnla_tools.io.labels import SPECS_DIR, accepted_objects

TASK_KINDS = ("original", "transformed", "multipriority", "multipriority_n")
SCHEMA_FILES = {
    "original": "asknav.schema.json",
    "transformed": "transformed.schema.json",
    "multipriority": "multipriority.schema.json",
    "multipriority_n": "multipriority_n.schema.json",
}
STOP = [0, 0, 0]
TASK_FOLDERS = ("asknav", "noroom")
_TASK_NAME = re.compile(rf"^({'|'.join(TASK_FOLDERS)})_({'|'.join(TASK_SPLITS)})\.json(\.gz)?$")


@dataclass(frozen=True)
class TaskProblem:
    """One problem in a task list: item position, the key (path such as ``paths[0][3]``) and what is wrong."""

    index: int
    field: str | None
    message: str

    def error(self, path: str | Path | None = None) -> DataError:
        return DataError(f"task {self.index}: {self.message}", path=path, field=self.field)


def load_schema(kind: str) -> dict[str, Any]:
    """The JSON Schema (of a whole file) for a task format."""
    if kind not in SCHEMA_FILES:
        raise DataError(f"unknown task format '{kind}' (expected one of {', '.join(TASK_KINDS)})", field="kind")
    return json.loads((SPECS_DIR / "schemas" / SCHEMA_FILES[kind]).read_text())


def _item_schema(kind: str) -> dict[str, Any]:
    schema = load_schema(kind)
    return dict(schema["definitions"]["task"], definitions=schema["definitions"])


@functools.cache
def item_validator(kind: str) -> Callable[[Any], Any]:
    """The item schema of ``kind`` compiled by ``fastjsonschema`` (raises ``JsonSchemaException``; no defaults filled in)."""
    return fastjsonschema.compile(_item_schema(kind), use_default=False)


def item_is_valid(kind: str, item: Any) -> bool:
    """Whether ``item`` satisfies the item schema of ``kind`` (fast; :func:`schema_problems` says why not)."""
    try:
        item_validator(kind)(item)
    except fastjsonschema.JsonSchemaException:
        return False
    return True


def detect_task_format(items: list[Any]) -> str:
    """One of :data:`TASK_KINDS`, decided by the keys of the first item."""
    if not isinstance(items, list) or not items:
        raise DataError("expected a non-empty JSON list of tasks")
    first = items[0]
    if not isinstance(first, dict):
        raise DataError("task 0: expected a JSON object")
    if "first_goal_viewpoints" in first or "second_goal_viewpoints" in first:
        return "multipriority"
    if "goal_viewpoints_per_subtask" in first or "num_subtasks" in first:
        return "multipriority_n"
    if "goal_viewpoints" in first or "initial_heading" in first:
        return "transformed"
    if "path_id" in first or "instructions" in first:
        return "original"
    raise DataError("task 0: cannot tell the task format (no path_id, goal_viewpoints or first_goal_viewpoints)")


def _key_path(parts: Iterable[Any]) -> str:
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _describe(error: jsonschema.ValidationError) -> tuple[str | None, str]:
    where = _key_path(error.absolute_path)
    if error.validator == "required":
        missing = next(k for k in error.validator_value if k not in error.instance)
        key = f"{where}.{missing}" if where else missing
        return key, f"missing key '{missing}'"
    if error.validator == "dependencies":
        return where or None, error.message
    return where or None, f"{where or 'item'}: {error.message}"


def schema_problems(items: list[Any], kind: str, limit: int | None = None) -> list[TaskProblem]:
    """Structural problems (first one of each bad item), up to ``limit`` items.

    ``fastjsonschema``'s compiled validator passes good items quickly; ``jsonschema``
    describes the bad ones.
    """
    item_schema = _item_schema(kind)
    fast = item_validator(kind)
    validator = jsonschema.Draft7Validator(item_schema)
    problems: list[TaskProblem] = []
    for index, item in enumerate(items):
        try:
            fast(item)
            continue
        except fastjsonschema.JsonSchemaException:
            pass
        error = jsonschema.exceptions.best_match(validator.iter_errors(item))
        if error is not None:
            field, message = _describe(error)
            problems.append(TaskProblem(index, field, message))
            if limit is not None and len(problems) >= limit:
                break
    return problems


def resolve_task_file(path: str | Path) -> Path:
    """``path``, or its gzip twin ``<path>.gz`` when only that exists (``vnla gen-mp --compress``)."""
    path = Path(path)
    if not path.exists() and path.suffix == ".json":
        twin = path.with_name(path.name + ".gz")
        if twin.exists():
            return twin
    return path


def read_task_text(path: str | Path) -> str:
    """The JSON text of a task file (``.json``, or gzip-compressed ``.json.gz``)."""
    path = resolve_task_file(path)
    try:
        data = path.read_bytes()
        if path.suffix == ".gz":
            data = gzip.decompress(data)
        return data.decode("utf-8")
    except FileNotFoundError:
        raise DataError("task file not found", path=path) from None
    except IsADirectoryError:
        raise DataError("is a folder, not a task file", path=path) from None
    except (OSError, EOFError, zlib.error) as exc:
        raise DataError(f"unreadable gzip task file ({exc})", path=path) from None
    except UnicodeDecodeError:
        raise DataError("task file is not UTF-8 text", path=path) from None


def parse_task_json(path: str | Path) -> list[Any]:
    """Load a task file as JSON (a list), without checking items."""
    path = resolve_task_file(path)
    try:
        items = json.loads(read_task_text(path))
    except json.JSONDecodeError as exc:
        raise DataError(f"invalid JSON: {exc.msg}", path=path, line=exc.lineno, column=exc.colno) from None
    if not isinstance(items, list):
        raise DataError("expected a JSON list of tasks", path=path)
    return items


def find_task_files(root: DataRoot) -> list[Path]:
    """Task files of a data root: ``asknav/``, ``noroom/`` and every ``mp/<type>/`` folder, named
    ``<asknav|noroom>_<split>.json`` (the multi-priority agent reads MP splits under these names too)."""
    folders = [root.path / kind for kind in TASK_FOLDERS]
    mp = root.path / "mp"
    if mp.is_dir():
        folders += sorted(p for p in mp.iterdir() if p.is_dir())
    return [
        p for folder in folders if folder.is_dir() for p in sorted(folder.glob("*.json*")) if _TASK_NAME.match(p.name)
    ]


def read_tasks(path: str | Path, kind: str | None = None) -> list[dict[str, Any]]:
    """Read a task file and validate every item against its schema; the first problem raises DataError.

    ``kind`` is one of :data:`TASK_KINDS`; by default it is detected from the first item's keys.
    """
    items = parse_task_json(path)
    if not items:
        return items
    try:
        kind = kind or detect_task_format(items)
    except DataError as exc:
        raise DataError(exc.message, path=path) from None
    problems = schema_problems(items, kind, limit=1)
    if problems:
        raise problems[0].error(path)
    return items


def write_tasks(path: str | Path, items: list[dict[str, Any]], kind: str | None = None) -> None:
    """Validate ``items`` (schema) and write them atomically with sorted keys and indent 4."""
    if items:
        kind = kind or detect_task_format(items)
        problems = schema_problems(items, kind, limit=1)
        if problems:
            raise problems[0].error(path)
    write_json(path, items)


def transform_original(item: Mapping[str, Any]) -> dict[str, Any]:
    """Original item -> the "transformed original" form the multi-priority agent reads (docs/reference/formats.md §4)."""
    out = {k: v for k, v in item.items() if k not in ("heading", "instructions", "path_id")}
    out["initial_heading"] = item["heading"]
    out["instruction"] = item["instructions"][0]
    out["instr_id"] = int(item["path_id"])
    out["goal_viewpoints"] = [p[-1] for p in item["paths"]]
    out["start_viewpoint"] = item["paths"][0][0]
    return out


# ---------------------------------------------------------------- checks against the graphs


def _walk_problem(graph: NavGraph, path: list[str], key: str) -> tuple[str, str] | None:
    for m, vp in enumerate(path):
        if vp not in graph.index:
            return f"{key}[{m}]", f"unknown viewpoint '{vp}' in scan {graph.scan}"
    ix = [graph.index[vp] for vp in path]
    for m in range(1, len(ix)):
        if not graph.adjacency[ix[m - 1], ix[m]]:
            return f"{key}[{m}]", f"{path[m - 1]} -> {path[m]} is not an edge of scan {graph.scan}"
    return None


def _stops(trajectory: list[list[int]]) -> int:
    return sum(1 for step in trajectory if list(step) == STOP)


def _item_problem(item: dict[str, Any], kind: str, graph: NavGraph, objects: set[str]) -> tuple[str, str] | None:
    paths = item["paths"]
    for k, path in enumerate(paths):
        found = _walk_problem(graph, path, f"paths[{k}]")
        if found:
            return found
    for key in ("start_viewpoint", "goal_viewpoints", "first_goal_viewpoints", "second_goal_viewpoints"):
        values = item.get(key)
        for vp in [values] if isinstance(values, str) else values or []:
            if vp not in graph.index:
                return key, f"unknown viewpoint '{vp}' in scan {graph.scan}"
    if len(item["trajectories"]) != len(paths):
        return "trajectories", f"{len(item['trajectories'])} trajectories for {len(paths)} paths"
    stops = {"multipriority": 2, "multipriority_n": item.get("num_subtasks")}.get(kind, 1)
    for k, trajectory in enumerate(item["trajectories"]):
        if not trajectory or list(trajectory[-1]) != STOP or _stops(trajectory) != stops:
            return f"trajectories[{k}]", f"must contain {stops} stop action(s) [0, 0, 0], the last at the end"
    starts = {p[0] for p in paths}
    if len(starts) != 1:
        return "paths", "paths do not share one start viewpoint"
    start = paths[0][0]
    if kind == "original":
        ends = [p[-1] for p in paths]
        for k, path in enumerate(paths):
            length = sum(graph.distance(a, b) for a, b in zip(path, path[1:]))
            if abs(length - graph.distance(start, path[-1])) > 1e-6:
                return f"paths[{k}]", "path is not a shortest path"
        if "distances" in item and len(item["distances"]) != len(ends):
            return "distances", f"{len(item['distances'])} distances for {len(paths)} paths"
        if item["object_name"] not in objects:
            return "object_name", f"'{item['object_name']}' is not an accepted object label"
    elif kind == "transformed":
        if item["start_viewpoint"] != start:
            return "start_viewpoint", "differs from the first node of the paths"
        if item["goal_viewpoints"] != [p[-1] for p in paths]:
            return "goal_viewpoints", "differ from the last nodes of the paths"
    else:
        if item["start_viewpoint"] != start:
            return "start_viewpoint", "differs from the first node of the paths"
        return _multipriority_problem(item, kind, paths, objects)
    return None


def _multipriority_problem(
    item: dict[str, Any], kind: str, paths: list[list[str]], objects: set[str]
) -> tuple[str, str] | None:
    if kind == "multipriority":
        goal_sets = [item["first_goal_viewpoints"], item["second_goal_viewpoints"]]
        names = {"first_object_name": item["first_object_name"], "second_object_name": item["second_object_name"]}
    else:
        goal_sets = item["goal_viewpoints_per_subtask"]
        n = item["num_subtasks"]
        for key in (
            "goal_viewpoints_per_subtask",
            "end_regions_per_subtask",
            "end_region_name_per_subtask",
            "object_name_per_subtask",
            "object_indices_per_subtask",
            "instruction_per_subtask",
        ):
            if key in item and len(item[key]) != n:
                return key, f"{len(item[key])} entries for {n} subtasks"
        names = {f"object_name_per_subtask[{k}]": name for k, name in enumerate(item["object_name_per_subtask"])}
    combinations = list(itertools.product(*goal_sets))
    if len(paths) != len(combinations):
        return "paths", f"{len(paths)} paths for {' x '.join(str(len(g)) for g in goal_sets)} goal combinations"
    for k, (path, goals) in enumerate(zip(paths, combinations)):
        position = 0
        for goal in goals[:-1]:
            position = path.index(goal, position) if goal in path[position:] else -1
            if position < 0:
                break
        if position < 0 or path[-1] != goals[-1]:
            return f"paths[{k}]", f"path does not pass the goals {', '.join(goals)} in order"
    for key, name in names.items():
        if name not in objects:
            return key, f"'{name}' is not an accepted object label"
    return None


def graph_problems(
    items: list[dict[str, Any]], graphs: Mapping[str, NavGraph], kind: str, limit: int | None = None
) -> list[TaskProblem]:
    """Problems of schema-valid items against the graphs: unknown scan or viewpoint, a path step that is
    not an edge, an original path that is not shortest, goals/paths/trajectories/stops that disagree."""
    objects = set(accepted_objects())
    problems: list[TaskProblem] = []
    for index, item in enumerate(items):
        graph = graphs.get(item["scan"])
        found = (
            ("scan", f"unknown scan '{item['scan']}'") if graph is None else _item_problem(item, kind, graph, objects)
        )
        if found:
            problems.append(TaskProblem(index, *found))
            if limit is not None and len(problems) >= limit:
                break
    return problems


def check_tasks(
    items: list[dict[str, Any]], graphs: Mapping[str, NavGraph], kind: str | None = None, path: str | Path | None = None
) -> None:
    """Raise DataError for the first schema or graph problem of ``items``."""
    if not items:
        return
    kind = kind or detect_task_format(items)
    problems = schema_problems(items, kind, limit=1) or graph_problems(items, graphs, kind, limit=1)
    if problems:
        raise problems[0].error(path)


_VIEWPOINT_KEYS = ("start_viewpoint", "goal_viewpoints", "first_goal_viewpoints", "second_goal_viewpoints")


def _viewpoint_problem(item: dict[str, Any], graph: NavGraph) -> tuple[str, str] | None:
    known = graph.index
    for key in _VIEWPOINT_KEYS:
        values = item.get(key)
        for m, vp in enumerate([values] if isinstance(values, str) else values or []):
            if vp not in known:
                where = key if isinstance(values, str) else f"{key}[{m}]"
                return where, f"unknown viewpoint '{vp}' in scan {graph.scan}"
    for k, goals in enumerate(item.get("goal_viewpoints_per_subtask") or []):
        for m, vp in enumerate(goals):
            if vp not in known:
                return f"goal_viewpoints_per_subtask[{k}][{m}]", f"unknown viewpoint '{vp}' in scan {graph.scan}"
    for k, path in enumerate(item.get("paths") or []):
        for m, vp in enumerate(path):
            if vp not in known:
                return f"paths[{k}][{m}]", f"unknown viewpoint '{vp}' in scan {graph.scan}"
    return None


def viewpoint_problems(
    items: list[dict[str, Any]], graphs: Mapping[str, NavGraph], limit: int | None = None
) -> list[TaskProblem]:
    """Scans and viewpoints of schema-valid items that the graphs do not know (every reader checks these)."""
    problems: list[TaskProblem] = []
    for index, item in enumerate(items):
        graph = graphs.get(item["scan"])
        found = ("scan", f"unknown scan '{item['scan']}'") if graph is None else _viewpoint_problem(item, graph)
        if found:
            problems.append(TaskProblem(index, *found))
            if limit is not None and len(problems) >= limit:
                break
    return problems


def check_viewpoints(
    items: list[dict[str, Any]], graphs: Mapping[str, NavGraph], path: str | Path | None = None
) -> None:
    """Raise DataError naming file, task and field for the first unknown scan or viewpoint."""
    problems = viewpoint_problems(items, graphs, limit=1)
    if problems:
        raise problems[0].error(path)
