"""Replay MatterSim recordings (golden/README.md formats) through BatchSimulator and the teacher.

Two line kinds, told apart by their keys: simulator traces (``initial_state`` + ``steps``) and
teacher trajectories (``goal_viewpoints`` + ``actions``). Ids, integers, action triples and list
order must agree exactly; headings, elevations, relative values and distances within 1e-4.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import NavGraph, load_graphs
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.nav.sim import BatchSimulator
from vnla_tools.nav.teacher import teacher_trajectories_batch

TOLERANCE = 1e-4
TRACE_KEYS = ("scan", "start_viewpoint", "start_heading", "initial_state", "steps")
TEACHER_KEYS = ("scan", "start_viewpoint", "start_heading", "goal_viewpoints", "actions", "viewpoints")
STATE_KEYS = ("viewpoint", "viewIndex", "heading", "elevation", "step", "navigable")


@dataclass
class FieldAgreement:
    """Agreement of one field: ``agree`` of ``total`` comparisons; ``max_error`` for float fields."""

    name: str
    exact: bool
    agree: int = 0
    total: int = 0
    max_error: float = 0.0

    def add(self, ok: bool | np.ndarray | Sequence[bool], error: float | np.ndarray | None = None) -> None:
        ok = np.asarray(ok, dtype=bool)
        self.agree += int(ok.sum())
        self.total += int(ok.size)
        if error is not None and np.size(error):
            self.max_error = max(self.max_error, float(np.max(error)))

    def add_close(self, ours: Iterable[float], theirs: Iterable[float]) -> None:
        err = np.abs(np.asarray(list(ours), dtype=np.float64) - np.asarray(list(theirs), dtype=np.float64))
        self.add(err <= TOLERANCE, err)

    @property
    def ok(self) -> bool:
        return self.agree == self.total


@dataclass
class ReplayReport:
    """Per-field agreement of one recordings file."""

    path: str
    traces: int = 0
    trajectories: int = 0
    fields: dict[str, FieldAgreement] = field(default_factory=dict)

    def agreement(self, name: str, exact: bool = True) -> FieldAgreement:
        """The (new or running) agreement record of field ``name``."""
        if name not in self.fields:
            self.fields[name] = FieldAgreement(name, exact)
        return self.fields[name]

    @property
    def ok(self) -> bool:
        return bool(self.fields) and all(f.ok for f in self.fields.values())

    def lines(self) -> list[str]:
        out = [f"{self.path}: {self.traces} simulator traces, {self.trajectories} teacher trajectories"]
        out.append(f"{'field':<26} {'compare':<10} {'agree/total':>17} {'max |err|':>10}")
        for f in self.fields.values():
            kind = "exact" if f.exact else f"<= {TOLERANCE:g}"
            err = "" if f.exact else f"{f.max_error:.2e}"
            flag = "" if f.ok else "  MISMATCH"
            out.append(f"{f.name:<26} {kind:<10} {f.agree:>8}/{f.total:<8} {err:>10}{flag}")
        out.append("full agreement" if self.ok else "DISAGREEMENT (see MISMATCH rows)")
        return out


def read_recordings(path: str | Path) -> tuple[list[tuple[int, dict]], list[tuple[int, dict]]]:
    """Parse a JSONL recordings file into (traces, teacher trajectories), each as (line, record)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise DataError("recordings file not found", path=path) from None
    traces, teacher = [], []
    for line_no, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DataError(f"invalid JSON: {exc.msg}", path=path, line=line_no) from None
        if not isinstance(rec, dict):
            raise DataError("expected a JSON object", path=path, line=line_no)
        if "steps" in rec or "initial_state" in rec:
            _require(rec, TRACE_KEYS, path, line_no)
            if not isinstance(rec["steps"], list):
                raise DataError("steps must be a list", path=path, line=line_no, field="steps")
            for state in [rec["initial_state"]] + [
                s.get("state") if isinstance(s, dict) else None for s in rec["steps"]
            ]:
                if not isinstance(state, dict):
                    raise DataError(
                        "every step needs an action and a state object", path=path, line=line_no, field="steps"
                    )
                _require(state, STATE_KEYS, path, line_no)
            for s in rec["steps"]:
                if not (
                    isinstance(s.get("action"), list)
                    and len(s["action"]) == 3
                    and all(isinstance(v, int) for v in s["action"])
                ):
                    raise DataError("action must be three integers", path=path, line=line_no, field="action")
            traces.append((line_no, rec))
        elif "goal_viewpoints" in rec or "actions" in rec:
            _require(rec, TEACHER_KEYS, path, line_no)
            if not rec["goal_viewpoints"]:
                raise DataError("goal_viewpoints is empty", path=path, line=line_no, field="goal_viewpoints")
            teacher.append((line_no, rec))
        else:
            raise DataError(
                "neither a simulator trace nor a teacher trajectory (unknown keys)", path=path, line=line_no
            )
    return traces, teacher


def _require(rec: dict, keys: Iterable[str], path: Path, line: int) -> None:
    for key in keys:
        if key not in rec:
            raise DataError("missing key", path=path, line=line, field=key)


def check_recordings(path: str | Path, root: DataRoot) -> ReplayReport:
    """Replay every line of ``path`` against the graphs of ``root`` and report per-field agreement."""
    traces, teacher = read_recordings(path)
    scans = sorted({rec["scan"] for _, rec in traces + teacher})
    graphs = load_graphs(root, scans)
    report = ReplayReport(str(path))
    if traces:
        replay_traces(BatchSimulator(graphs), [rec for _, rec in traces], report, [n for n, _ in traces], path)
    if teacher:
        replay_teacher(graphs, [rec for _, rec in teacher], report, [n for n, _ in teacher], path)
    return report


def _check_starts(graphs: dict[str, NavGraph], recs: list[dict], lines: list[int], path: str | Path) -> None:
    """Name the file line of a start (or goal) viewpoint the graphs do not have or do not include."""
    for rec, line in zip(recs, lines):
        graph = graphs[rec["scan"]]
        for key in ("start_viewpoint", "goal_viewpoints"):
            for vp in rec.get(key, []) if key == "goal_viewpoints" else [rec[key]]:
                if vp not in graph.index:
                    raise DataError(f"unknown viewpoint '{vp}' in scan {rec['scan']}", path=path, line=line, field=key)
        if not graph.included[graph.ix(rec["start_viewpoint"])]:
            raise DataError("start viewpoint is not included", path=path, line=line, field="start_viewpoint")


def replay_traces(
    sim: BatchSimulator, recs: list[dict], report: ReplayReport, lines: list[int], path: str | Path = ""
) -> None:
    """Replay simulator traces all at once (one batch), comparing every recorded state."""
    report.traces += len(recs)
    _check_starts(sim.tables.graphs, recs, lines, path)
    sim.new_episodes(
        [r["scan"] for r in recs],
        [r["start_viewpoint"] for r in recs],
        [r["start_heading"] for r in recs],
        [r.get("start_elevation", 0.0) for r in recs],
    )
    _compare_states(sim.states(), [r["initial_state"] for r in recs], report)
    longest = max(len(r["steps"]) for r in recs)
    for t in range(longest):
        live = np.array([t < len(r["steps"]) for r in recs])
        actions = np.zeros((len(recs), 3), dtype=np.int64)
        actions[live] = [r["steps"][t]["action"] for r, on in zip(recs, live) if on]
        valid = (actions[:, 0] >= 0) & (actions[:, 0] < sim.nav_count)
        report.agreement("action index valid").add(valid[live])
        actions[~valid] = 0  # a recorded move our list cannot make: counted above, replayed as a no-op
        sim.make_actions(actions)
        ours = [s for s, on in zip(sim.states(), live) if on]
        _compare_states(ours, [r["steps"][t]["state"] for r, on in zip(recs, live) if on], report)


def _compare_states(ours: list[dict], gold: list[dict], report: ReplayReport) -> None:
    for s, g in zip(ours, gold):
        report.agreement("viewpoint").add(s["viewpoint"] == g["viewpoint"])
        report.agreement("viewIndex").add(s["view_index"] == g["viewIndex"])
        report.agreement("step").add(s["step"] == g["step"])
        ids, gids = [n[0] for n in s["navigable"]], [n[0] for n in g["navigable"]]
        report.agreement("navigable ids (ordered)").add(ids == gids)
        report.agreement("heading", exact=False).add_close([s["heading"]], [g["heading"]])
        report.agreement("elevation", exact=False).add_close([s["elevation"]], [g["elevation"]])
        if ids == gids:
            for k, name in enumerate(("rel_heading", "rel_elevation", "rel_distance"), start=1):
                report.agreement(name, exact=False).add_close(
                    [n[k] for n in s["navigable"]], [n[k] for n in g["navigable"]]
                )


def replay_teacher(
    graphs: dict[str, NavGraph], recs: list[dict], report: ReplayReport, lines: list[int], path: str | Path = ""
) -> None:
    """Roll the teacher from every recorded start (one batch) and compare actions, viewpoints, paths."""
    report.trajectories += len(recs)
    _check_starts(graphs, recs, lines, path)
    try:
        rolled = teacher_trajectories_batch(
            graphs,
            [r["scan"] for r in recs],
            [r["start_viewpoint"] for r in recs],
            [r["start_heading"] for r in recs],
            [[r["goal_viewpoints"]] for r in recs],
        )
    except DataError as exc:
        raise DataError(f"teacher trajectories: {exc.message}", path=path, field=exc.field) from None
    for rec, (actions, viewpoints) in zip(recs, rolled):
        gold_actions = [list(a) for a in rec["actions"]]
        n = max(len(actions), len(gold_actions))
        report.agreement("teacher action").add(
            [i < len(actions) and i < len(gold_actions) and actions[i] == gold_actions[i] for i in range(n)]
        )
        report.agreement("teacher actions (episode)").add(actions == gold_actions)
        report.agreement("teacher viewpoints").add(viewpoints == rec["viewpoints"])
        graph = graphs[rec["scan"]]
        start = graph.ix(rec["start_viewpoint"])
        goals = [graph.ix(g) for g in rec["goal_viewpoints"]]
        dist = graph.distances[start, goals]
        nearest = goals[int(np.argmin(dist))]
        if "shortest_path" in rec:
            report.agreement("shortest_path").add(
                [graph.ids[i] for i in graph.path_indices(start, nearest)] == rec["shortest_path"]
            )
        if "shortest_distance" in rec:
            report.agreement("shortest_distance", exact=False).add_close(
                [float(np.min(dist))], [rec["shortest_distance"]]
            )
