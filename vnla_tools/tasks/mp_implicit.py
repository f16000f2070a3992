"""Implicit multi-priority tasks of one house (docs/reference/datasets.md §4, v3 generator).

Per-house tables: start viewpoint -> start region (last item wins), region -> start region name
(last item wins), E[r] = items with exactly one path whose end region is r, Regions = sorted keys
of E. Every item is a start item in file order and runs the budgeted loop of the spec: per
candidate the draws are ``near = choice(E[R])``, ``r_far = choice(Regions)`` and, unless
``r_far == R``, ``far = choice(E[r_far])`` and ``U = random()`` (U before any check). Checks in
order: 4 (near on the stored shortest path start -> far), the path check, the window on the
start -> near -> far teacher trajectory, 5 (short < long).

Each start item draws from its own generator (seeded by seed, scope, scan and the item's position
in the house).
That keeps the spec's draw order inside a start item while making start items independent, so
their candidates are drawn ahead and evaluated together in large batches; a start item's
unused look-ahead draws affect nothing else. Results are then taken in start-item order, and the
house stops at ``cap`` tasks exactly where the sequential loop would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vnla_tools.errors import DataError
from vnla_tools.tasks.mp_common import (
    CODE_REASON,
    DUPLICATE,
    NOT_SHORTER,
    ON_PATH,
    REASON_CODE,
    SAME_REGION,
    UNREACHABLE,
    WINDOW,
    House,
    HouseContext,
    HouseOutcome,
    Window,
    item_rng,
)
from vnla_tools.tasks.mp_legs import start_states

FIRST_BUDGET = 5
SUCCESS_BUDGET = 15


@dataclass(frozen=True)
class ImplicitParams:
    """Parameters of implicit generation (defaults: the dissertation's datasets)."""

    cap: int = 3000
    window: Window = Window(10, 50, 0)
    dedupe: bool = False
    lookahead: int = 24
    items_per_round: int = 256


@dataclass
class _Walk:
    """The budgeted loop of one start item, fed with evaluated candidates in draw order."""

    budget: int = FIRST_BUDGET
    got_one: bool = False
    done: bool = False

    def consume(self, valid: bool) -> None:
        if not valid:
            self.budget -= 1
        elif not self.got_one:
            self.budget, self.got_one = SUCCESS_BUDGET, True
        if self.budget <= 0:
            self.done = True


def house_tables(house: House) -> tuple[dict[int, int], dict[int, str], dict[int, list[int]]]:
    """(start viewpoint -> region, region -> start region name, E) as the v3 generator builds them."""
    region_of: dict[int, int] = {}
    name_of: dict[int, str] = {}
    ends: dict[int, list[int]] = {}
    for k, item in enumerate(house.items):
        region_of[item.start] = item.start_region
        name_of[item.start_region] = item.start_region_name
        if len(item.goals) == 1:
            if len(item.end_regions) != 1:
                raise DataError(
                    f"item {item.position}: a single-goal item must have exactly one end region, got {item.end_regions}",
                    field="end_regions",
                )
            ends.setdefault(int(item.end_regions[0]), []).append(k)
    return region_of, name_of, ends


def on_path(next_hop: np.ndarray, starts: np.ndarray, targets: np.ndarray, probes: np.ndarray) -> np.ndarray:
    """Whether ``probes`` lies on the stored shortest path starts -> targets (both ends included)."""
    cur = starts.copy()
    hit = cur == probes
    live = (cur != targets) & (cur >= 0)
    while live.any():
        cur = np.where(live, next_hop[np.maximum(cur, 0), targets], cur)
        hit |= live & (cur == probes)
        live &= (cur != targets) & (cur >= 0)
    return hit


def _draw(
    rng, near_pool: list[int], regions: list[int], ends: dict[int, list[int]], region: int
) -> tuple[int, int, int, float]:
    """One candidate's draws in the spec's order; far = -1 when the far region is the start region."""
    near = rng.choice(near_pool)
    r_far = rng.choice(regions)
    if r_far == region:
        return near, r_far, -1, 0.0
    far = rng.choice(ends[r_far])
    return near, r_far, far, rng.random()


def evaluate(
    ctx: HouseContext, starts: np.ndarray, headings: np.ndarray, nears: np.ndarray, fars: np.ndarray, window: Window
):
    """(reason code, short length, long length) of implicit candidates given as source item indices."""
    items = ctx.house.items
    s = starts
    near_goal = np.array([items[k].goals[0] for k in nears], dtype=np.int64)
    far_goal = np.array([items[k].goals[0] for k in fars], dtype=np.int64)
    m = len(s)
    code = np.zeros(m, dtype=np.int64)
    code[ctx.hops[s, far_goal] < 0] = REASON_CODE[UNREACHABLE]
    hit = on_path(ctx.graph.next_hop.astype(np.int64), s, far_goal, near_goal)
    code = np.where((code == 0) & hit, REASON_CODE[ON_PATH], code)
    states = start_states(ctx.graph, s, headings)
    todo = np.flatnonzero(code == 0)
    path_code, short = ctx.chain(s[todo], states[todo], np.stack([near_goal[todo], far_goal[todo]], axis=1))
    code[todo] = path_code
    short_all = np.zeros(m, dtype=np.int64)
    short_all[todo] = short
    code = np.where((code == 0) & ~window.valid(short_all), REASON_CODE[WINDOW], code)
    todo = np.flatnonzero(code == 0)
    long_all = np.zeros(m, dtype=np.int64)
    _, long_all[todo] = ctx.chain(
        s[todo], states[todo], np.stack([far_goal[todo], near_goal[todo]], axis=1), check_paths=False
    )
    code = np.where((code == 0) & (short_all >= long_all), REASON_CODE[NOT_SHORTER], code)
    return code, short_all, long_all


def implicit_task(
    ctx: HouseContext, start_item: int, near: int, far: int, u: float, short: int, long: int, region: int, name: str
) -> dict:
    """The task of a valid candidate (no ``instr_id``)."""
    graph, items = ctx.graph, ctx.house.items
    s, n, f = items[start_item], items[near], items[far]
    state = int(start_states(graph, np.array([s.start]), np.array([s.heading]))[0])
    path, actions = ctx.replay(s.start, state, [n.goals[0], f.goals[0]])
    instruction = f"{n.instruction} {f.instruction}" if u >= 0.5 else f"{f.instruction} {n.instruction}"
    return {
        "scan": ctx.house.scan,
        "instruction": instruction,
        "start_viewpoint": graph.ids[s.start],
        "initial_heading": s.heading,
        "start_region": region,
        "start_region_name": name,
        "first_goal_viewpoints": [graph.ids[n.goals[0]]],
        "second_goal_viewpoints": [graph.ids[f.goals[0]]],
        "first_end_regions": n.end_regions,
        "first_end_region_name": n.end_region_name,
        "second_end_region": f.end_regions,
        "second_end_region_name": f.end_region_name,
        "first_object_name": n.object_name,
        "second_object_name": f.object_name,
        "first_object_indices": n.object_indices,
        "second_object_indices": f.object_indices,
        "paths": [path],
        "trajectories": [actions],
        "short_path_length": short,
        "long_path_length": long,
        "source_path_ids": [n.path_id, f.path_id],
    }


def implicit_tasks(house: House, records: list[tuple]) -> list[dict]:
    """Task dicts of valid candidates (records = (start, near, far, U, short, long)), in order."""
    region_of, name_of, _ = house_tables(house)
    ctx = HouseContext(house)
    out = []
    for k, near, far, u, short, long in records:
        region = region_of[house.items[k].start]
        out.append(implicit_task(ctx, k, near, far, u, short, long, region, name_of[region]))
    return out


def implicit_house(house: House, params: ImplicitParams, seed: int, scope: str) -> HouseOutcome:
    """Valid implicit candidates of one house in the sequential loop's order, at most ``params.cap``."""
    outcome = HouseOutcome(house.scan, [])
    region_of, name_of, ends = house_tables(house)
    if not ends:
        outcome.notes.append(f"{house.scan}: no single-goal items, no implicit task possible")
        return outcome
    regions = sorted(ends)
    ctx = HouseContext(house)
    items = house.items
    seen: set[tuple[int, float, int, int]] = set()
    for first in range(0, len(items), params.items_per_round):
        block = range(first, min(len(items), first + params.items_per_round))
        lookahead = _Lookahead(ctx, region_of, ends, regions, params, seed, scope)
        lookahead.run(block)
        for k in block:
            region = region_of[items[k].start]
            if region not in ends:
                outcome.removed["start_region_without_goals"] += 1
                continue
            walk = _Walk()
            position = 0
            while not walk.done:
                if position == len(lookahead.results[k]):
                    lookahead.extend(k)  # only with dedupe: duplicates changed the budget path
                near, far, u, code, short, long = lookahead.results[k][position]
                position += 1
                outcome.candidates += 1
                valid = code == 0
                if valid and params.dedupe:
                    key = (items[k].start, items[k].heading, items[near].goals[0], items[far].goals[0])
                    if key in seen:
                        valid, code = False, REASON_CODE[DUPLICATE]
                    seen.add(key)
                walk.consume(valid)
                if not valid:
                    outcome.removed[CODE_REASON[code]] += 1
                    continue
                outcome.records.append((k, near, far, u, short, long))
                if len(outcome.records) >= params.cap:
                    return outcome
    return outcome


class _Lookahead:
    """Draws and evaluates candidates of many start items together, ahead of their budget loops.

    ``run`` gives every start item of a block (with a non-empty E[R]) as many evaluated candidates
    as its budget loop consumes when no candidate is a duplicate; ``extend`` draws more for one
    item when dedupe makes its loop run longer.
    """

    def __init__(
        self, ctx: HouseContext, region_of, ends, regions, params: ImplicitParams, seed: int, scope: str
    ) -> None:
        self.ctx, self.region_of, self.ends, self.regions = ctx, region_of, ends, regions
        self.params, self.seed, self.scope = params, seed, scope
        self.rngs: dict[int, object] = {}
        self.results: dict[int, list[tuple]] = {}

    def run(self, block: range) -> None:
        items = self.ctx.house.items
        walks = {}
        for k in block:
            if self.region_of[items[k].start] in self.ends:
                self.rngs[k] = item_rng(self.seed, self.scope, self.ctx.house.scan, k)
                self.results[k] = []
                walks[k] = _Walk()
        active = list(walks)
        while active:
            fresh = self._evaluate(active)
            for k in active:
                for result in fresh[k]:
                    if walks[k].done:
                        break
                    self.results[k].append(result)
                    walks[k].consume(result[3] == 0)
            active = [k for k in active if not walks[k].done]

    def extend(self, k: int) -> None:
        self.results[k].extend(self._evaluate([k])[k])

    def _evaluate(self, keys: list[int]) -> dict[int, list[tuple]]:
        """``lookahead`` fresh candidates per start item: (near, far, U, code, short, long)."""
        items = self.ctx.house.items
        draws = []
        for k in keys:
            region = self.region_of[items[k].start]
            for _ in range(self.params.lookahead):
                draws.append((k,) + _draw(self.rngs[k], self.ends[region], self.regions, self.ends, region))
        real = [j for j, d in enumerate(draws) if d[3] >= 0]
        code = np.full(len(draws), REASON_CODE[SAME_REGION], dtype=np.int64)
        short = np.zeros(len(draws), dtype=np.int64)
        long = np.zeros(len(draws), dtype=np.int64)
        if real:
            sel = [draws[j] for j in real]
            starts = np.array([items[d[0]].start for d in sel], dtype=np.int64)
            headings = np.array([items[d[0]].heading for d in sel])
            nears = np.array([d[1] for d in sel], dtype=np.int64)
            fars = np.array([d[3] for d in sel], dtype=np.int64)
            code[real], short[real], long[real] = evaluate(self.ctx, starts, headings, nears, fars, self.params.window)
        out: dict[int, list[tuple]] = {k: [] for k in keys}
        for j, d in enumerate(draws):
            out[d[0]].append((d[1], d[3], d[4], int(code[j]), int(short[j]), int(long[j])))
        return out
