"""Machinery shared by the multi-priority generators (docs/reference/datasets.md §2): source items, houses,
filter reasons, the action window, chained teacher legs and the final shuffle / cut / renumbering.
"""

from __future__ import annotations

import random
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeVar

import numpy as np

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import NavGraph
from vnla_tools.io.task_writer import Trajectory
from vnla_tools.tasks.mp_legs import INCOMPLETE, HouseLegs, hop_counts

T = TypeVar("T")

# Filter reasons, in the order the generators test them. Counts are per rejected candidate
# (the first failing check of its first failing goal combination).
SAME_REGION = "same_region"  # implicit: the far region drawn is the start region
ON_PATH = "first_goal_on_path"  # implicit check 4: a goal on the stored path between two other points
UNREACHABLE = "unreachable"  # no path between two viewpoints of a leg (the code would crash)
START_ADJACENT = "start_adjacent_first_goal"  # filter 1: len(P1) < 3
GOAL_ADJACENT = "goal_adjacent_next_goal"  # filter 2: len(P_k) < 3 for a later leg
WINDOW = "window"  # filter 3: action count outside the window
NOT_SHORTER = "not_shorter"  # implicit check 5: the start-room-first best order not strictly shortest
DUPLICATE = "duplicate"  # implicit with dedupe: the same (start, heading, goals) again
REASONS = (SAME_REGION, ON_PATH, UNREACHABLE, START_ADJACENT, GOAL_ADJACENT, WINDOW, NOT_SHORTER, DUPLICATE)
REASON_CODE = {name: k + 1 for k, name in enumerate(REASONS)}
CODE_REASON = {k + 1: name for k, name in enumerate(REASONS)}


@dataclass(frozen=True)
class SourceItem:
    """One original AskNav / NoRoom item, reduced to what multi-priority generation uses."""

    position: int  # index in its source file
    path_id: int
    start: int  # viewpoint index in the house graph
    heading: float
    goals: tuple[int, ...]  # last node of every path, in path order
    instruction: str  # instructions[0]
    object_name: str
    object_indices: list
    end_regions: list
    end_region_name: str
    start_region: int
    start_region_name: str


@dataclass
class House:
    """A house's graph and its source items in file order."""

    scan: str
    graph: NavGraph
    items: list[SourceItem]


def source_item(raw: dict, position: int, graph: NavGraph, source: Path | str) -> SourceItem:
    """Reduce one original item; DataError naming the file, item and key on anything unusable."""

    def fail(message: str, key: str) -> DataError:
        return DataError(f"item {position}: {message}", path=source, field=key)

    paths = raw.get("paths")
    if not isinstance(paths, list) or not paths or not all(isinstance(p, list) and p for p in paths):
        raise fail("expected a non-empty list of non-empty paths", "paths")
    start_id = paths[0][0]
    if any(p[0] != start_id for p in paths):
        raise fail("paths do not share one start viewpoint", "paths")
    ids = [start_id] + [p[-1] for p in paths]
    unknown = [vp for vp in ids if vp not in graph.index]
    if unknown:
        raise fail(f"viewpoint '{unknown[0]}' is not in scan {graph.scan}", "paths")
    instructions = raw.get("instructions")
    if not isinstance(instructions, list) or not instructions or not isinstance(instructions[0], str):
        raise fail("expected a non-empty list of instruction strings", "instructions")
    for key in ("path_id", "start_region"):
        if not isinstance(raw.get(key), int) or isinstance(raw.get(key), bool):
            raise fail("expected an integer", key)
    if not isinstance(raw.get("heading"), (int, float)) or isinstance(raw.get("heading"), bool):
        raise fail("expected a number", "heading")
    for key in ("object_name", "start_region_name"):
        if not isinstance(raw.get(key), str):
            raise fail("expected a string", key)
    for key in ("object_indices", "end_regions"):
        if not isinstance(raw.get(key, []), list):
            raise fail("expected a list", key)
    name = raw.get("end_region_name", "")
    if not isinstance(name, str):
        raise fail("expected a string", "end_region_name")
    return SourceItem(
        position=position,
        path_id=raw["path_id"],
        start=graph.index[start_id],
        heading=float(raw["heading"]),
        goals=tuple(graph.index[vp] for vp in ids[1:]),
        instruction=instructions[0],
        object_name=raw["object_name"],
        object_indices=list(raw.get("object_indices", [])),
        end_regions=list(raw.get("end_regions", [])),
        end_region_name=name,
        start_region=raw["start_region"],
        start_region_name=raw["start_region_name"],
    )


def group_houses(items: Sequence[dict], graphs: dict[str, NavGraph], source: Path | str) -> list[House]:
    """Group original items by scan (houses in order of first appearance, file order inside)."""
    houses: dict[str, House] = {}
    for position, raw in enumerate(items):
        scan = raw.get("scan") if isinstance(raw, dict) else None
        if not isinstance(scan, str):
            raise DataError(f"item {position}: expected an object with a string scan", path=source, field="scan")
        graph = graphs.get(scan)
        if graph is None:
            raise DataError(
                f"item {position}: unknown scan '{scan}' (no connectivity graph in the data root)",
                path=source,
                field="scan",
            )
        house = houses.setdefault(scan, House(scan, graph, []))
        house.items.append(source_item(raw, position, graph, source))
    return list(houses.values())


@dataclass(frozen=True)
class Window:
    """Valid teacher-trajectory sizes: ``lo <= len(trajectory) - offset <= hi`` (docs/reference/datasets.md §3, §4)."""

    lo: int
    hi: int
    offset: int

    def valid(self, lengths: np.ndarray) -> np.ndarray:
        counted = np.asarray(lengths) - self.offset
        return (counted >= self.lo) & (counted <= self.hi) & (np.asarray(lengths) < INCOMPLETE)


def window_for(
    generator: str, n_subtasks: int, counts_final_stop: bool | None, bounds: tuple[int, int] | None
) -> Window:
    """The action window of a generator.

    Bounds: ``(5 * N, 25 * N)`` for N subtasks, i.e. 10..50 for two (VNLA's 25 actions per subtask
    at most), unless ``bounds`` is given. Counted actions: by default the code's rule per generator
    (explicit/noroom ``len - 1``, implicit ``len``); ``counts_final_stop`` True counts every entry
    (``len``) and False every entry but the final stop (``len - 1``) for both generators.
    """
    lo, hi = bounds if bounds is not None else (5 * n_subtasks, 25 * n_subtasks)
    if not 0 <= lo <= hi:
        raise DataError(f"invalid action window {lo}..{hi}", field="window")
    if counts_final_stop is None:
        offset = 0 if generator == "implicit" else 1
    else:
        offset = 0 if counts_final_stop else 1
    return Window(lo, hi, offset)


class HouseContext:
    """Per-house arrays used by every check: edge counts of stored shortest paths and teacher legs."""

    def __init__(self, house: House, goals: Sequence[int] | None = None) -> None:
        """``goals``: every goal viewpoint legs may lead to (default: the goals of the house's items)."""
        self.house = house
        self.graph = house.graph
        self.hops = hop_counts(house.graph)
        if goals is None:
            goals = sorted({g for item in house.items for g in item.goals})
        self.legs = HouseLegs(house.graph, np.array(sorted(set(goals)), dtype=np.int64))
        self._paths: dict[tuple[int, int], list[str]] = {}
        self._legs: dict[tuple[int, int], tuple[list[list[int]], int]] = {}

    def chain(
        self, starts: np.ndarray, states: np.ndarray, goals: np.ndarray, check_paths: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Path check and teacher length of ordered single-goal legs, for many combinations at once.

        ``starts``/``states`` [m] start viewpoints and states, ``goals`` [m, L] one goal per leg.
        Returns (reason code [m], 0 = the path check passed; trajectory length [m], only
        meaningful where the code is 0). Leg k's check is len(P_k) >= 3 with P_k the stored
        shortest path between its ends (filter 1 for the first leg, filter 2 after); with
        ``check_paths`` False only reachability is checked (implicit check 5's reverse order).
        """
        m, n_legs = goals.shape
        code = self.path_code(starts, goals, check_paths)
        total = np.zeros(m, dtype=np.int64)
        ok = np.flatnonzero(code == 0)
        state = np.asarray(states, dtype=np.int64)[ok]
        for k in range(n_legs):
            slots = self.legs.slots(goals[ok, k])
            self.legs.ensure(slots)
            length = self.legs.length(slots, state)
            total[ok] += length
            state = self.legs.end_state(slots, np.where(length < INCOMPLETE, state, 0))
        return code, np.minimum(total, INCOMPLETE)

    def path_code(self, starts: np.ndarray, goals: np.ndarray, check_paths: bool = True) -> np.ndarray:
        """Reason code [m] of :meth:`chain`'s reachability and path checks alone (0 = passed)."""
        code = np.zeros(len(goals), dtype=np.int64)
        prev = np.asarray(starts, dtype=np.int64)
        for k in range(goals.shape[1]):
            hops = self.hops[prev, goals[:, k]]
            code = np.where((code == 0) & (hops < 0), REASON_CODE[UNREACHABLE], code)
            if check_paths:
                adjacent = REASON_CODE[START_ADJACENT if k == 0 else GOAL_ADJACENT]
                code = np.where((code == 0) & (hops < 2), adjacent, code)
            prev = goals[:, k]
        return code

    def replay(self, start: int, state: int, goals: Sequence[int]) -> tuple[list[str], list[list[int]]]:
        """Stored path (P1 + P2[1:] + ...) and teacher trajectory of one goal combination.

        Legs and shortest paths are cached: candidates of one house share most of them.
        """
        path = [self.graph.ids[start]]
        legs = []
        prev = start
        for goal in goals:
            path.extend(self._path(prev, goal))
            leg, state = self._leg(goal, state)
            legs.append(leg)
            prev = goal
        return path, Trajectory(legs)

    def _path(self, a: int, b: int) -> list[str]:
        """Viewpoint ids of the stored shortest path a -> b without its first node (cached)."""
        key = (a, b)
        found = self._paths.get(key)
        if found is None:
            found = self._paths[key] = [self.graph.ids[v] for v in self.graph.path_indices(a, b)[1:]]
        return found

    def _leg(self, goal: int, state: int) -> tuple[list[list[int]], int]:
        key = (goal, state)
        found = self._legs.get(key)
        if found is None:
            slot = int(self.legs.slots(np.array([goal]))[0])
            self.legs.ensure(np.array([slot]))
            found = self._legs[key] = self.legs.actions(slot, state)
        return found


@dataclass
class HouseOutcome:
    """Valid candidates of one house as compact records, and how many candidates each filter removed.

    Records become task dicts only for the tasks that survive the global shuffle and cut
    (``explicit_tasks`` / ``implicit_tasks``), so evaluation splits do not replay thousands of
    tasks they then drop.
    """

    scan: str
    records: list[tuple]
    candidates: int = 0
    removed: Counter = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)


def item_rng(seed: int, scope: str, scan: str, position: int) -> random.Random:
    """The generator of one start item (string seeds are hashed with SHA-512: stable across runs)."""
    return random.Random(f"{seed}/{scope}/{scan}/{position}")


def shuffled(tasks: list[T], seed: int, scope: str) -> list[T]:
    """Seeded global shuffle of the concatenated houses (the code's shuffle was unseeded)."""
    rng = random.Random(f"{seed}/{scope}/shuffle")
    order = list(range(len(tasks)))
    rng.shuffle(order)
    return [tasks[k] for k in order]
