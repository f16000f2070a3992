"""Navigation metrics from ``episodes.parquet`` rows (spec/metrics.md), for 1..N subtasks.

Defaults are the original code's definitions (every reported table came from them); the prose
readings are options: ``room_match="region"`` (same region instance as a goal instead of same room
type), ``length="start_to_stop"`` (d(p_0, p_T) instead of the walked length) and ``ordered=True``
(multi-priority task success requires the subtasks in priority order).

Families by ``task_type``: ``asknav``/``noroom`` (§1), ``explicit``/``noroom_mp`` (§2),
``implicit`` (§3). Every family also gets SPL, nDTW and SDTW against the teacher's reference path
and MultiON's ordered-target measures Progress and PPL. A mean over no items is NaN.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import NavGraph

DEFAULT_RADIUS = 2.0
COMPARISONS = ("<=", "<")
ROOM_MATCHES = ("label", "region")
LENGTH_MODES = ("walked", "start_to_stop")
ORIGINAL_TYPES = ("asknav", "noroom")
EXPLICIT_TYPES = ("explicit", "noroom_mp")
IMPLICIT_TYPES = ("implicit",)
TASK_TYPES = ORIGINAL_TYPES + EXPLICIT_TYPES + IMPLICIT_TYPES
ROOMLESS_TYPES = ("noroom", "noroom_mp")  # goals of one object type may lie in rooms of any type

HISTOGRAM_BINS = 10
HISTOGRAM_LABELS = tuple(f"{(k + 1) / HISTOGRAM_BINS:.1f}" for k in range(HISTOGRAM_BINS))

# Asking-teacher reasons (docs/reference/formats.md §9, docs/reference/oracles.md §3) grouped for the report, in display order.
REASON_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("deviated", ("deviate",)),
    ("confused", ("uncertain",)),
    ("unmoved", ("unmoved",)),
    ("budget", ("why_not",)),
    ("at goal, not stopping", ("arrive",)),
    ("no teacher reason", ("pass", "exceed")),
)
OTHER_REASON = "other"

REQUIRED_COLUMNS = (
    "task_id",
    "scan",
    "seed",
    "task_type",
    "n_subtasks",
    "trajectory",
    "rooms",
    "regions",
    "step_lengths",
    "goal_dists",
    "goal_rooms",
    "goal_regions",
    "reference_path",
    "reference_length",
    "reference_dists",
    "short_path_length",
    "long_path_length",
)


@dataclass(frozen=True)
class MetricOptions:
    """How a run is scored: success radius and test, and the prose/code readings."""

    radius: float = DEFAULT_RADIUS
    comparison: str = "<="
    room_match: str = "label"
    length: str = "walked"
    ordered: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.radius, (int, float)) and math.isfinite(self.radius) and self.radius > 0):
            raise DataError(f"success radius must be a finite number > 0, got {self.radius!r}", field="radius")
        if self.comparison not in COMPARISONS:
            raise DataError(f"comparison must be one of {COMPARISONS}, got {self.comparison!r}", field="comparison")
        if self.room_match not in ROOM_MATCHES:
            raise DataError(f"room_match must be one of {ROOM_MATCHES}, got {self.room_match!r}", field="room_match")
        if self.length not in LENGTH_MODES:
            raise DataError(f"length must be one of {LENGTH_MODES}, got {self.length!r}", field="length")

    def within(self, distances: np.ndarray | float) -> np.ndarray:
        """The success test ``d <= r`` (or ``d < r``) elementwise."""
        d = np.asarray(distances, dtype=np.float64)
        return d <= self.radius if self.comparison == "<=" else d < self.radius

    def record(self) -> dict[str, Any]:
        """The fields every metrics dict carries."""
        return {
            "radius": float(self.radius),
            "comparison": self.comparison,
            "room_match": self.room_match,
            "length_mode": self.length,
            "ordered": bool(self.ordered),
        }


def _options(radius: float, comparison: str, room_match: str, length: str, ordered: bool) -> MetricOptions:
    return MetricOptions(float(radius), comparison, room_match, length, bool(ordered))


# ----------------------------------------------------------------------------------------------
# Per-episode scoring


def _where(row: Mapping[str, Any]) -> str:
    return f"task {row['task_id']} (seed {row['seed']})"


def _floats(value: Any, row: Mapping[str, Any], name: str, length: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(list(value), dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(f"{_where(row)}: expected a list of numbers", field=name) from None
    if length is not None and len(arr) != length:
        raise DataError(f"{_where(row)}: expected {length} entries, got {len(arr)}", field=name)
    return arr


def _strings(value: Any, row: Mapping[str, Any], name: str, length: int | None = None) -> list[str]:
    if value is None:
        raise DataError(f"{_where(row)}: missing list", field=name)
    items = [str(v) for v in value]
    if length is not None and len(items) != length:
        raise DataError(f"{_where(row)}: expected {length} entries, got {len(items)}", field=name)
    return items


def _last_arrival(hit: np.ndarray) -> int:
    """Start of the final run of True values ending at the last index (hit[-1] must be True)."""
    misses = np.flatnonzero(~hit)
    return int(misses[-1] + 1) if len(misses) else 0


def ordered_completion_steps(hit: np.ndarray) -> list[int]:
    """Completion step of each subtask done in priority order (greedy earliest), MultiON-style.

    Subtask k < N-1 completes at the first step >= the previous completion with a goal within r;
    the last completes at T when the agent stops within r of it and arrived there (its final stretch
    within r began) no earlier than the previous completion.
    """
    n, length = hit.shape
    done: list[int] = []
    t_prev = 0
    for k in range(n - 1):
        later = np.flatnonzero(hit[k, t_prev:])
        if not len(later):
            return done
        t_prev += int(later[0])
        done.append(t_prev)
    if hit[n - 1, length - 1] and _last_arrival(hit[n - 1]) >= (done[-1] if done else 0):
        done.append(length - 1)
    return done


def any_order_completion_steps(hit: np.ndarray) -> list[int]:
    """Completion step of each subtask done in any order, -1 where not (implicit tasks with N >= 3).

    The subtask whose goal the agent stops within r of (the last in priority order if several)
    completes at T; every other one at its first step within r. Without such a stop, the goal
    reached last (by first arrival) is not completed when every goal was reached: all complete
    exactly when every goal was reached and the agent stops at one of them.
    """
    n, length = hit.shape
    done = [int(np.argmax(row)) if row.any() else -1 for row in hit]
    stopped = np.flatnonzero(hit[:, length - 1])
    if len(stopped):
        done[int(stopped[-1])] = length - 1
    elif min(done) >= 0:
        done[int(np.argmax(done))] = -1
    return done


def _ordered_shortest(graph: NavGraph, start: str, goals: Sequence[Sequence[str]]) -> list[float]:
    """Shortest length start -> G_1 -> ... -> G_m for every m (goal sets, min over their members)."""
    lengths: list[float] = []
    frontier_ix = np.array([graph.ix(start)])
    frontier_cost = np.zeros(1)
    for goal_set in goals:
        gix = np.array([graph.ix(g) for g in goal_set])
        cost = (frontier_cost[:, None] + graph.distances[np.ix_(frontier_ix, gix)]).min(axis=0)
        lengths.append(float(cost.min()))
        frontier_ix, frontier_cost = gix, cost
    return lengths


def _dtw_batch(costs: Sequence[np.ndarray], chunk: int = 512) -> np.ndarray:
    """Dynamic-time-warping distance of each [T_e, K_e] cost matrix, vectorised across episodes."""
    out = np.full(len(costs), np.nan)
    for lo in range(0, len(costs), chunk):
        part = costs[lo : lo + chunk]
        rows = np.array([c.shape[0] for c in part])
        cols = np.array([c.shape[1] for c in part])
        n, tm, km = len(part), int(rows.max()), int(cols.max())
        grid = np.full((n, tm, km), np.inf)
        for e, c in enumerate(part):
            grid[e, : c.shape[0], : c.shape[1]] = c
        prev = np.full((n, km + 1), np.inf)
        prev[:, 0] = 0.0
        for i in range(tm):
            cur = np.full((n, km + 1), np.inf)
            for j in range(1, km + 1):
                best = np.minimum(np.minimum(prev[:, j], prev[:, j - 1]), cur[:, j - 1])
                cur[:, j] = grid[:, i, j - 1] + best
            ending = np.flatnonzero(rows == i + 1)
            out[lo + ending] = cur[ending, cols[ending]]
            prev = cur
    return out


def _room_ok(
    rooms: list[str], regions: np.ndarray, t: int, goal_room: str, goal_regions: Any, opts: MetricOptions
) -> bool:
    if opts.room_match == "region":
        return bool(regions[t] >= 0 and int(regions[t]) in {int(g) for g in goal_regions})
    return bool(goal_room != "" and rooms[t] == goal_room)


def _score_row(
    row: Mapping[str, Any], opts: MetricOptions, graphs: Mapping[str, NavGraph] | None
) -> tuple[dict[str, Any], np.ndarray]:
    """Per-episode record, and the reference-distance rows of the moving trajectory points (for DTW)."""
    task_type = str(row["task_type"])
    if task_type not in TASK_TYPES:
        expected = ", ".join(TASK_TYPES)
        raise DataError(
            f"{_where(row)}: unknown task_type '{task_type}' (expected one of {expected})", field="task_type"
        )
    traj = _strings(row["trajectory"], row, "trajectory")
    if not traj:
        raise DataError(f"{_where(row)}: empty trajectory", field="trajectory")
    length = len(traj)
    last = length - 1
    n_sub = int(row["n_subtasks"])
    if n_sub < 1 or (task_type in ORIGINAL_TYPES and n_sub != 1) or (task_type not in ORIGINAL_TYPES and n_sub < 2):
        raise DataError(f"{_where(row)}: n_subtasks {n_sub} does not fit task_type {task_type}", field="n_subtasks")
    steps_len = _floats(row["step_lengths"], row, "step_lengths", last)
    goal_dists = list(row["goal_dists"])
    if len(goal_dists) != n_sub:
        raise DataError(f"{_where(row)}: expected {n_sub} subtask lists, got {len(goal_dists)}", field="goal_dists")
    gd = np.stack([_floats(g, row, "goal_dists", length) for g in goal_dists])
    rooms = _strings(row["rooms"], row, "rooms", length)
    regions = _floats(row["regions"], row, "regions", length).astype(np.int64)
    goal_rooms = _strings(row["goal_rooms"], row, "goal_rooms", n_sub)
    goal_regions = list(row["goal_regions"])
    if len(goal_regions) != n_sub:
        raise DataError(f"{_where(row)}: expected {n_sub} subtask lists, got {len(goal_regions)}", field="goal_regions")
    ref_path = _strings(row["reference_path"], row, "reference_path")
    ref_len = float(row["reference_length"])
    ref_rows = list(row["reference_dists"])
    if len(ref_rows) != length:
        raise DataError(f"{_where(row)}: expected {length} rows, got {len(ref_rows)}", field="reference_dists")
    ref_d = np.stack([_floats(r, row, "reference_dists", len(ref_path)) for r in ref_rows]) if ref_path else None
    if ref_d is None:
        raise DataError(f"{_where(row)}: empty reference path", field="reference_path")

    hit = opts.within(gd)
    walked = float(steps_len.sum())
    if opts.length == "walked":
        path_length = walked
    elif ref_path[0] == traj[0]:
        path_length = float(ref_d[last, 0])
    elif graphs is not None and row["scan"] in graphs:
        path_length = graphs[row["scan"]].distance(traj[0], traj[last])
    else:
        raise DataError(
            f"{_where(row)}: length=start_to_stop needs reference_path to start at p_0 or the graphs",
            field="reference_path",
        )

    rec: dict[str, Any] = {
        "task_id": str(row["task_id"]),
        "scan": str(row["scan"]),
        "seed": int(row["seed"]),
        "task_type": task_type,
        "n_subtasks": n_sub,
        "steps": last,
        "length": path_length,
        "walked_length": walked,
        "nav_error": float(gd[-1, last]),
        "oracle_error": float(gd[-1].min()),
        "success": bool(hit[-1, last]),
        "oracle_success": bool(hit[-1].any()),
        "time_budget": float(row["time_budget"]) if row.get("time_budget") is not None else math.nan,
    }
    if task_type == "asknav":
        if goal_rooms[0] == "" and opts.room_match == "label":
            raise DataError(f"{_where(row)}: AskNav goals must share one room label", field="goal_rooms")
        rec["room_success"] = _room_ok(rooms, regions, last, goal_rooms[0], goal_regions[0], opts)

    first_t = int(np.argmin(gd[0]))  # earliest point attaining the minimum
    rec["first_nav_error"] = float(gd[0, first_t])
    rec["first_success"] = bool(hit[0, first_t])
    rec["second_nav_error"] = rec["nav_error"]
    rec["second_success"] = rec["success"]
    if task_type not in ROOMLESS_TYPES:
        rec["first_room_success"] = _room_ok(rooms, regions, first_t, goal_rooms[0], goal_regions[0], opts)
        rec["second_room_success"] = _room_ok(rooms, regions, last, goal_rooms[-1], goal_regions[-1], opts)

    completion = ordered_completion_steps(hit)
    in_order = len(completion) == n_sub
    if task_type in ORIGINAL_TYPES:
        task_success = rec["success"]
    elif opts.ordered:
        task_success = in_order
    else:
        task_success = bool(hit[:-1].any(axis=1).all() and rec["success"])
    rec["task_success"] = task_success

    if task_type in IMPLICIT_TYPES:
        # every teacher stop but the last dropped (one for two subtasks), to compare with agent steps
        short, long = int(row["short_path_length"]) - (n_sub - 1), int(row["long_path_length"]) - (n_sub - 1)
        if short < 0 or long < 0:
            raise DataError(
                f"{_where(row)}: implicit task without short/long teacher path lengths", field="short_path_length"
            )
        # w1: the stop's distance to the nearest goal of a non-final subtask; w2: the final goal's oracle error
        w1, w2 = float(gd[:-1, last].min()), float(gd[-1].min())
        every_goal = bool(hit.any(axis=1).all())
        rec.update(
            wrong_first_nav_error=w1,
            wrong_second_nav_error=w2,
            wrong_order_success=bool(not rec["success"] and opts.within(w1) and every_goal),
            short_steps=short,
            long_steps=long,
        )

    rec["progress"] = len(completion) / n_sub
    m = len(completion)
    if m == 0:
        rec["ppl"] = 0.0
    else:
        if m == n_sub:
            shortest = ref_len
        elif m == 1:
            shortest = float(gd[0, 0])
        elif graphs is not None and row["scan"] in graphs:
            goals = [list(g) for g in row["goal_viewpoints"]][:m]
            shortest = _ordered_shortest(graphs[row["scan"]], traj[0], goals)[-1]
        else:
            shortest = math.nan
        agent = float(steps_len[: completion[-1]].sum())
        denom = max(agent, shortest)
        rec["ppl"] = rec["progress"] * (shortest / denom if denom > 0 else 1.0)
    denom = max(walked, ref_len)
    rec["spl"] = float(task_success) * (ref_len / denom if denom > 0 else 1.0)

    moved = np.ones(length, dtype=bool)
    moved[1:] = np.array(traj[1:]) != np.array(traj[:-1])  # turns repeat a viewpoint: one DTW point each
    return rec, ref_d[moved]


def per_episode(
    episodes: pd.DataFrame,
    radius: float = DEFAULT_RADIUS,
    comparison: str = "<=",
    *,
    room_match: str = "label",
    length: str = "walked",
    ordered: bool = False,
    graphs: Mapping[str, NavGraph] | None = None,
) -> pd.DataFrame:
    """One row per episode: success flags, errors, length/steps, SPL, nDTW, SDTW, Progress, PPL.

    ``graphs`` (optional) gives PPL for N > 2 subtasks when an intermediate goal was the last one
    reached (NaN without them) and ``length="start_to_stop"`` when the reference path does not
    start at p_0.
    """
    opts = _options(radius, comparison, room_match, length, ordered)
    missing = [c for c in REQUIRED_COLUMNS if c not in episodes.columns]
    if missing:
        raise DataError(f"episode table lacks columns: {', '.join(missing)}", field=missing[0])
    records, costs = [], []
    for row in episodes.to_dict("records"):
        rec, cost = _score_row(row, opts, graphs)
        records.append(rec)
        costs.append(cost)
    frame = pd.DataFrame.from_records(records)
    if not records:
        return frame
    ref_sizes = np.array([c.shape[1] for c in costs], dtype=np.float64)
    dtw = _dtw_batch(costs)
    frame["ndtw"] = np.exp(-dtw / (ref_sizes * opts.radius))
    frame["sdtw"] = frame["ndtw"] * frame["task_success"].astype(float)
    return frame


# ----------------------------------------------------------------------------------------------
# Summaries


def _mean(values: pd.Series | np.ndarray) -> float:
    """Plain mean (NaN over no items; a NaN item makes the mean NaN)."""
    arr = np.asarray(values, dtype=np.float64)
    return float(arr.mean()) if arr.size else math.nan


def _common(scored: pd.DataFrame) -> dict[str, float]:
    out: dict[str, float] = {"num": int(len(scored))}
    for key in ("length", "steps", "time_budget", "spl", "ndtw", "sdtw", "progress", "ppl"):
        out[key] = _mean(scored[key])
    return out


def _original_summary(scored: pd.DataFrame, task_type: str) -> dict[str, float]:
    out = {
        "success_rate": _mean(scored["success"]),
        "oracle_rate": _mean(scored["oracle_success"]),
        "nav_error": _mean(scored["nav_error"]),
        "oracle_error": _mean(scored["oracle_error"]),
        **_common(scored),
    }
    if task_type == "asknav":
        out["room_success_rate"] = _mean(scored["room_success"])
    return out


def _mp_summary(scored: pd.DataFrame, task_type: str) -> dict[str, float]:
    s1, s2 = scored["first_success"].astype(bool), scored["second_success"].astype(bool)
    task = scored["task_success"].astype(bool)
    out = {
        "both_succeed_rate": _mean(task),
        "task_success_rate": _mean(task),
        "first_success_rate": _mean(s1),
        "second_success_rate": _mean(s2),
        "first_succeed_second_fail_rate": _mean(s1 & ~s2),
        "first_fail_second_succeed_rate": _mean(~s1 & s2),
        "both_fail_rate": _mean(~s1 & ~s2),
        "first_nav_error": _mean(scored["first_nav_error"]),
        "second_nav_error": _mean(scored["second_nav_error"]),
        "oracle_error": _mean(scored["oracle_error"]),
        "oracle_rate": _mean(scored["oracle_success"]),
        "both_succeed_steps": _mean(scored.loc[task, "steps"]),
        **_common(scored),
    }
    if task_type not in ROOMLESS_TYPES:
        out["first_room_success_rate"] = _mean(scored["first_room_success"])
        out["second_room_success_rate"] = _mean(scored["second_room_success"])
    if task_type in IMPLICIT_TYPES:
        wrong = scored["wrong_order_success"].astype(bool)
        good = scored.loc[task]
        bad = scored.loc[wrong]
        correct_actual = _mean(good["steps"])
        correct_longer = _mean(good["long_steps"])
        out.update(
            correct_order_success_rate=out["task_success_rate"],
            wrong_order_success_rate=_mean(wrong),
            correct_and_wrong_order_success_rate=out["task_success_rate"] + _mean(wrong),
            correct_order_actual_steps=correct_actual,
            correct_order_longer_steps=correct_longer,
            correct_order_expected_steps=_mean(0.5 * good["short_steps"] + 0.5 * good["long_steps"]),
            successful_step_savings=correct_longer - correct_actual,
            wrong_order_actual_steps=_mean(bad["steps"]),
            wrong_order_expected_steps=_mean(0.5 * bad["short_steps"] + 0.5 * bad["long_steps"]),
            wrong_order_shorter_steps=_mean(bad["short_steps"]),
            wrong_first_nav_error=_mean(scored["wrong_first_nav_error"]),
            wrong_second_nav_error=_mean(scored["wrong_second_nav_error"]),
        )
    return out


def _single_type(types: Sequence[str], what: str) -> str:
    found = sorted(set(types))
    if len(found) > 1:
        raise DataError(f"{what} mixes task types {', '.join(found)}; score them separately", field="task_type")
    return found[0]


def summarize_scored(scored: pd.DataFrame, opts: MetricOptions) -> dict[str, Any]:
    """Aggregate :func:`per_episode` rows into the spec's metrics dict (MP + ``original_*`` if mixed)."""
    out: dict[str, Any] = opts.record()
    if scored.empty:
        out.update(task_type=None, num=0)
        return out
    is_original = scored["task_type"].isin(ORIGINAL_TYPES)
    original, mp = scored[is_original], scored[~is_original]
    if len(mp):
        task_type = _single_type(mp["task_type"].tolist(), "episode table")
        out.update(_mp_summary(mp, task_type), task_type=task_type)
        if len(original):
            orig_type = _single_type(original["task_type"].tolist(), "original items")
            orig = _original_summary(original, orig_type)
            out.update(
                original_num=int(len(original)),
                original_nav_errors=orig["nav_error"],
                original_success_rate=orig["success_rate"],
                original_room_success_rate=orig.get("room_success_rate", math.nan),
                original_trajectory_lengths=orig["length"],
                original_trajectory_steps=orig["steps"],
            )
        if mp["n_subtasks"].max() > 2:
            out["n_subtasks"] = int(mp["n_subtasks"].max())
    else:
        task_type = _single_type(original["task_type"].tolist(), "episode table")
        out.update(_original_summary(original, task_type), task_type=task_type)
    return out


def summarize(
    episodes: pd.DataFrame,
    radius: float = DEFAULT_RADIUS,
    comparison: str = "<=",
    *,
    room_match: str = "label",
    length: str = "walked",
    ordered: bool = False,
    graphs: Mapping[str, NavGraph] | None = None,
) -> dict[str, Any]:
    """Metrics of one results table (all rows pooled), dispatching on ``task_type`` (docs/reference/metrics.md §1-3).

    Rates are fractions in [0, 1]; errors and lengths in metres. The dict records ``radius``,
    ``comparison`` and the reading options.
    """
    opts = _options(radius, comparison, room_match, length, ordered)
    scored = per_episode(
        episodes, radius, comparison, room_match=room_match, length=length, ordered=ordered, graphs=graphs
    )
    return summarize_scored(scored, opts)


def summarize_seeds(
    episodes: pd.DataFrame,
    radius: float = DEFAULT_RADIUS,
    comparison: str = "<=",
    *,
    room_match: str = "label",
    length: str = "walked",
    ordered: bool = False,
    graphs: Mapping[str, NavGraph] | None = None,
) -> dict[str, Any]:
    """Per-seed metrics and their mean, sample std (ddof 1) and 1.95·SEM over seeds.

    Returns ``{radius, comparison, ..., seeds, per_seed: {seed: metrics}, mean, std, sem195}``;
    std and sem195 are NaN with a single seed.
    """
    opts = _options(radius, comparison, room_match, length, ordered)
    scored = per_episode(
        episodes, radius, comparison, room_match=room_match, length=length, ordered=ordered, graphs=graphs
    )
    out: dict[str, Any] = opts.record()
    seeds = sorted(int(s) for s in scored["seed"].unique()) if len(scored) else []
    per_seed = {str(s): summarize_scored(scored[scored["seed"] == s], opts) for s in seeds}
    numeric = sorted(
        {k for m in per_seed.values() for k, v in m.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
        - set(opts.record())
    )
    mean, std, sem = {}, {}, {}
    for key in numeric:
        values = np.array([per_seed[str(s)].get(key, math.nan) for s in seeds], dtype=np.float64)
        mean[key] = float(values.mean()) if len(values) else math.nan
        if len(values) > 1:
            std[key] = float(values.std(ddof=1))
            sem[key] = 1.95 * std[key] / math.sqrt(len(values))
        else:
            std[key] = sem[key] = math.nan
    types = {m.get("task_type") for m in per_seed.values()}
    out.update(
        seeds=seeds,
        task_type=next(iter(types)) if len(types) == 1 else None,
        per_seed=per_seed,
        mean=mean,
        std=std,
        sem195=sem,
    )
    return out


def jsonable(obj: Any) -> Any:
    """``obj`` with NaN/inf floats replaced by None and numpy scalars by Python ones (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# ----------------------------------------------------------------------------------------------
# Trajectory validity


def check_trajectory_edges(episodes: pd.DataFrame, graphs: Mapping[str, NavGraph]) -> None:
    """Reject a trajectory that has a step which is neither a stay nor an edge of the scan's graph."""
    for row in episodes[["task_id", "seed", "scan", "trajectory"]].to_dict("records"):
        scan = str(row["scan"])
        if scan not in graphs:
            raise DataError(f"{_where(row)}: unknown scan '{scan}'", field="scan")
        graph = graphs[scan]
        traj = _strings(row["trajectory"], row, "trajectory")
        unknown = [v for v in traj if v not in graph.index]
        if unknown:
            raise DataError(f"{_where(row)}: viewpoint '{unknown[0]}' is not in scan {scan}", field="trajectory")
        ix = np.array([graph.index[v] for v in traj], dtype=np.int64)
        a, b = ix[:-1], ix[1:]
        bad = np.flatnonzero((a != b) & ~graph.adjacency[a, b])
        if len(bad):
            t = int(bad[0])
            raise DataError(
                f"{_where(row)}: step {t} {traj[t]} -> {traj[t + 1]} is not an edge of scan {scan}",
                field="trajectory",
            )


# ----------------------------------------------------------------------------------------------
# Help requests (docs/reference/metrics.md §4)


def _ask_bins(episodes: pd.DataFrame) -> tuple[list[np.ndarray], list[list[str]], int]:
    """Per episode: histogram bin of every ask step; its recorded reasons; number of episodes."""
    bins, reasons = [], []
    for row in episodes[["task_id", "seed", "trajectory", "ask_steps", "ask_reasons"]].to_dict("records"):
        length = len(row["trajectory"])
        steps = np.asarray(list(row["ask_steps"]), dtype=np.int64)
        if len(steps) and (steps.min() < 0 or steps.max() >= length):
            raise DataError(f"{_where(row)}: ask step outside 0..{length - 1}", field="ask_steps")
        # exact integer form of ceil(10 (i+1) / L) - 1
        bins.append((HISTOGRAM_BINS * (steps + 1) + length - 1) // length - 1)
        why = [str(r) for r in row["ask_reasons"]] if row["ask_reasons"] is not None else []
        if why and len(why) != len(steps):
            raise DataError(f"{_where(row)}: {len(why)} reasons for {len(steps)} ask steps", field="ask_reasons")
        reasons.append(why)
    return bins, reasons, len(bins)


def help_histogram(episodes: pd.DataFrame) -> dict[str, Any]:
    """Share (%) of help requests per normalised-time bin (a, a+0.1], plus mean asks per episode.

    ``percent`` sums to 100 over the bins (NaN everywhere when there was no request).
    """
    bins, _, n_episodes = _ask_bins(episodes)
    flat = np.concatenate(bins) if bins else np.zeros(0, dtype=np.int64)
    counts = np.bincount(flat, minlength=HISTOGRAM_BINS)
    total = int(counts.sum())
    percent = (100.0 * counts / total).tolist() if total else [math.nan] * HISTOGRAM_BINS
    return {
        "labels": list(HISTOGRAM_LABELS),
        "counts": counts.tolist(),
        "percent": percent,
        "n_asks": total,
        "n_episodes": n_episodes,
        "mean_asks_per_episode": total / n_episodes if n_episodes else math.nan,
    }


def reason_group(reason: str) -> str:
    """Display group of an asking-teacher reason (``other`` for unknown ones)."""
    for name, members in REASON_GROUPS:
        if reason in members:
            return name
    return OTHER_REASON


def ask_reason_breakdown(episodes: pd.DataFrame) -> dict[str, Any]:
    """Help requests by asking-teacher reason: counts and % per group, and counts per group per bin.

    Only episodes that recorded reasons count (``n_recorded`` asks); groups with no request are kept
    (count 0) in :data:`REASON_GROUPS` order, ``other`` only when present.
    """
    bins, reasons, _ = _ask_bins(episodes)
    names = [g for g, _ in REASON_GROUPS]
    by_bin = {g: [0] * HISTOGRAM_BINS for g in names}
    for ep_bins, ep_reasons in zip(bins, reasons):
        for b, r in zip(ep_bins.tolist(), ep_reasons):
            group = reason_group(r)
            by_bin.setdefault(group, [0] * HISTOGRAM_BINS)[b] += 1
    counts = {g: sum(v) for g, v in by_bin.items()}
    total = sum(counts.values())
    return {
        "groups": list(by_bin),
        "counts": counts,
        "percent": {g: (100.0 * c / total if total else math.nan) for g, c in counts.items()},
        "by_bin": by_bin,
        "n_recorded": total,
        "labels": list(HISTOGRAM_LABELS),
    }
