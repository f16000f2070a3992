"""Explicit (and NoRoom) multi-priority tasks of one house, N ordered subtasks (docs/reference/datasets.md §3, §5).

Candidates are ordered N-tuples of distinct source items (T1, ..., TN). ``lexicographic`` (the
code's order, default) enumerates ``i1 < i2 < ... < iN`` in house order; ``shuffled`` visits every
ordered N-tuple of distinct items (both orders of a pair) in a seeded random order. A candidate is
valid when every goal combination in G1 x ... x GN (first subtask's goals outermost) passes, leg by
leg, the path check len(P_k) >= 3 and, on the whole teacher trajectory, the action window.
Candidates are evaluated in chunks with array look-ups (:class:`HouseContext`); the house stops at
``cap`` valid tasks (or after ``max_candidates`` candidates).
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from vnla_tools.tasks.mp_common import (
    CODE_REASON,
    REASON_CODE,
    WINDOW,
    House,
    HouseContext,
    HouseOutcome,
    SourceItem,
    Window,
)
from vnla_tools.tasks.mp_legs import start_states

PAIRINGS = ("lexicographic", "shuffled")
ORDINALS = ("first", "second")


@dataclass(frozen=True)
class ExplicitParams:
    """Parameters of explicit / NoRoom generation (defaults: the dissertation's datasets)."""

    n_subtasks: int = 2
    cap: int = 3000
    window: Window = Window(10, 50, 1)
    pairing: str = "lexicographic"
    max_candidates: int | None = None
    chunk: int = 4096


def candidate_chunks(n_items: int, params: ExplicitParams, seed: str) -> Iterator[np.ndarray]:
    """Chunks [m, N] of candidate item tuples in the order of ``params.pairing``."""
    n_sub = params.n_subtasks
    if n_items < n_sub:
        return
    if params.pairing == "lexicographic":
        combos = itertools.combinations(range(n_items), n_sub)
        while True:
            block = list(itertools.islice(combos, params.chunk))
            if not block:
                return
            yield np.array(block, dtype=np.int64)
    total = 1
    for k in range(n_sub):
        total *= n_items - k
    rng = random.Random(f"{seed}/pairing")
    if total <= 1 << 24:
        order = np.random.default_rng(rng.getrandbits(64)).permutation(total)
        for start in range(0, total, params.chunk):
            yield _decode_tuples(order[start : start + params.chunk], n_items, n_sub)
        return
    seen: set[int] = set()
    while len(seen) < total:
        picked: list[int] = []
        while len(picked) < params.chunk and len(seen) < total:
            flat = rng.randrange(total)
            if flat not in seen:
                seen.add(flat)
                picked.append(flat)
        yield _decode_tuples(np.array(picked, dtype=np.int64), n_items, n_sub)


def _decode_tuples(flat: np.ndarray, n_items: int, n_sub: int) -> np.ndarray:
    """Flat indices in [0, n (n-1) ... (n-N+1)) -> ordered tuples of distinct items (mixed radix)."""
    digits = []
    rest = np.asarray(flat, dtype=np.int64)
    for k in range(n_sub - 1, -1, -1):
        base = n_items - k
        digits.append(rest % base)
        rest = rest // base
    digits.reverse()
    out = np.zeros((len(flat), n_sub), dtype=np.int64)
    for k in range(n_sub):
        value = digits[k].copy()
        chosen = np.sort(out[:, :k], axis=1)
        for c in range(k):  # the value-th item not chosen yet: skip chosen items in ascending order
            value += value >= chosen[:, c]
        out[:, k] = value
    return out


def _combinations(items: list[SourceItem], cands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(candidate row of each combination, goals [c, N]) with the first subtask's goals outermost."""
    row = np.arange(len(cands), dtype=np.int64)
    goals = np.zeros((len(cands), 0), dtype=np.int64)
    for k in range(cands.shape[1]):
        lists = [items[i].goals for i in cands[row, k]]
        counts = np.array([len(g) for g in lists], dtype=np.int64)
        row = np.repeat(row, counts)
        goals = np.concatenate(
            [np.repeat(goals, counts, axis=0), np.fromiter(itertools.chain.from_iterable(lists), np.int64)[:, None]],
            axis=1,
        )
    return row, goals


def evaluate(ctx: HouseContext, cands: np.ndarray, window: Window) -> np.ndarray:
    """Reason code of every candidate (0 = valid): first failing check of its first failing combination."""
    items = ctx.house.items
    row, goals = _combinations(items, cands)
    first = cands[row, 0]
    starts = np.array([items[i].start for i in first], dtype=np.int64)
    headings = np.array([items[i].heading for i in first])
    code, total = ctx.chain(starts, start_states(ctx.graph, starts, headings), goals)
    code = np.where((code == 0) & ~window.valid(total), REASON_CODE[WINDOW], code)
    failing = np.where(code > 0, np.arange(len(code)), len(code))
    bounds = np.searchsorted(row, np.arange(len(cands)))
    first_fail = np.minimum.reduceat(failing, bounds) if len(failing) else failing
    return np.where(first_fail < len(code), code[np.minimum(first_fail, len(code) - 1)], 0)


def explicit_task(ctx: HouseContext, members: list[SourceItem]) -> dict:
    """The task of a valid candidate (no ``instr_id``); first_/second_ keys for N = 2, lists beyond."""
    graph = ctx.graph
    t1 = members[0]
    state = int(start_states(graph, np.array([t1.start]), np.array([t1.heading]))[0])
    paths, trajectories = [], []
    for goals in itertools.product(*(m.goals for m in members)):
        path, actions = ctx.replay(t1.start, state, goals)
        paths.append(path)
        trajectories.append(actions)
    task = {
        "scan": ctx.house.scan,
        "instruction": "first " + " then ".join(m.instruction for m in members),
        "start_viewpoint": graph.ids[t1.start],
        "initial_heading": t1.heading,
        "start_region": t1.start_region,
        "start_region_name": t1.start_region_name,
        "paths": paths,
        "trajectories": trajectories,
        "source_path_ids": [m.path_id for m in members],
    }
    task.update(subtask_fields(graph, members))
    return task


def subtask_fields(graph, members: list[SourceItem]) -> dict:
    """Goal/region/object keys: docs/reference/formats.md §5 names for two subtasks, ``*_per_subtask`` lists for more."""
    if len(members) == 2:
        out: dict[str, Any] = {}
        for ordinal, m in zip(ORDINALS, members):
            out[f"{ordinal}_goal_viewpoints"] = [graph.ids[g] for g in m.goals]
            out[f"{ordinal}_end_region_name"] = m.end_region_name
            out[f"{ordinal}_object_name"] = m.object_name
            out[f"{ordinal}_object_indices"] = m.object_indices
        out["first_end_regions"] = members[0].end_regions
        out["second_end_region"] = members[1].end_regions  # sic: no trailing s (docs/reference/formats.md §5)
        return out
    return {
        "num_subtasks": len(members),
        "goal_viewpoints_per_subtask": [[graph.ids[g] for g in m.goals] for m in members],
        "end_regions_per_subtask": [m.end_regions for m in members],
        "end_region_name_per_subtask": [m.end_region_name for m in members],
        "object_name_per_subtask": [m.object_name for m in members],
        "object_indices_per_subtask": [m.object_indices for m in members],
        "instruction_per_subtask": [m.instruction for m in members],
    }


def explicit_tasks(house: House, records: list[tuple]) -> list[dict]:
    """Task dicts of valid candidates (records = member item indices), in the given order."""
    ctx = HouseContext(house)
    return [explicit_task(ctx, [house.items[i] for i in record]) for record in records]


def explicit_house(house: House, params: ExplicitParams, seed: str) -> HouseOutcome:
    """Valid explicit candidates of one house, in candidate order, at most ``params.cap``."""
    outcome = HouseOutcome(house.scan, [])
    if len(house.items) < params.n_subtasks:
        outcome.notes.append(f"{house.scan}: {len(house.items)} item(s), fewer than {params.n_subtasks} subtasks")
        return outcome
    ctx = HouseContext(house)
    limit = params.max_candidates
    for cands in candidate_chunks(len(house.items), params, seed):
        if limit is not None:
            cands = cands[: max(0, limit - outcome.candidates)]
            if not len(cands):
                outcome.notes.append(f"{house.scan}: stopped at the candidate limit {limit}")
                break
        codes = evaluate(ctx, cands, params.window)
        for cand, code in zip(cands.tolist(), codes.tolist()):
            outcome.candidates += 1
            if code:
                outcome.removed[CODE_REASON[code]] += 1
                continue
            outcome.records.append(tuple(cand))
            if len(outcome.records) >= params.cap:
                return outcome
    return outcome
