"""Implicit multi-priority tasks of one house (docs/reference/datasets.md §4: the v3 generator and its N-subtask extension).

Per-house tables: start viewpoint -> start region (last item wins), region -> start region name
(last item wins), E[r] = items with exactly one path whose end region is r, Regions = sorted keys
of E. Every item is a start item in file order and runs the budgeted loop of the spec: per
candidate the draws are ``near = choice(E[R])``, then per further subtask ``r = choice(Regions)``
and, unless ``r == R``, an item ``choice(E[r])``; then the sentence order (two subtasks: ``U =
random()``; more: a shuffle). Checks in order: 4 (a goal on a stored shortest path it must avoid),
the path check and the window on the reference order's teacher trajectory, 5 (the reference order
strictly shorter than every order not starting at the start-room goal). For two subtasks these
are the spec's near-on-path check, start -> near -> far and short < long.

Each start item draws from its own generator (seeded by seed, scope, scan and the item's position
in the house).
That keeps the spec's draw order inside a start item while making start items independent, so
their candidates are drawn ahead and evaluated together in large batches; a start item's
unused look-ahead draws affect nothing else. Results are then taken in start-item order, and the
house stops at ``cap`` tasks exactly where the sequential loop would.
"""

from __future__ import annotations

import itertools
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
from vnla_tools.tasks.mp_explicit import subtask_fields
from vnla_tools.tasks.mp_legs import start_states

FIRST_BUDGET = 5
SUCCESS_BUDGET = 15


@dataclass(frozen=True)
class ImplicitParams:
    """Parameters of implicit generation (defaults: the dissertation's datasets)."""

    cap: int = 3000
    window: Window = Window(10, 50, 0)
    n_subtasks: int = 2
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
    rng, n_subtasks: int, near_pool: list[int], regions: list[int], ends: dict[int, list[int]], region: int
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """One candidate's draws in the spec's order: (items in draw order, items in sentence order).

    The start-room item first, then per further subtask a region and an item of it; a region equal
    to the start region ends the draws (both tuples empty). Sentence order: for two subtasks one
    ``U`` (``U >= 0.5``: the start-room sentence first), for more a uniform shuffle.
    """
    members = [rng.choice(near_pool)]
    for _ in range(n_subtasks - 1):
        drawn = rng.choice(regions)
        if drawn == region:
            return (), ()
        members.append(rng.choice(ends[drawn]))
    if n_subtasks == 2:
        texts = members if rng.random() >= 0.5 else members[::-1]
    else:
        texts = rng.sample(members, n_subtasks)
    return tuple(members), tuple(texts)


def visit_orders(n_subtasks: int) -> np.ndarray:
    """[n!, n] every visiting order of n goals, lexicographic: the (n-1)! orders starting at goal 0 come first."""
    return np.array(list(itertools.permutations(range(n_subtasks))), dtype=np.int64)


def goal_on_path(next_hop: np.ndarray, starts: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Check 4 for candidates ``goals`` [m, n] (column 0 the start-room goal): whether any goal is on a path it must avoid.

    (a) goal 0 on the stored shortest path from the start to any other goal; (b) any goal on the
    stored shortest path between two other goals, in either direction (none for n = 2).
    """
    nh = next_hop.astype(np.int64)
    n = goals.shape[1]
    hit = np.zeros(len(goals), dtype=bool)
    for j in range(1, n):
        hit |= on_path(nh, starts, goals[:, j], goals[:, 0])
    for i in range(n):
        for a, b in itertools.permutations([k for k in range(n) if k != i], 2):
            hit |= on_path(nh, goals[:, a], goals[:, b], goals[:, i])
    return hit


def _order_lengths(ctx: HouseContext, starts: np.ndarray, states: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Teacher trajectory length of each visiting order ``goals`` [m, n]; 0 where a leg is unreachable."""
    code, total = ctx.chain(starts, states, goals, check_paths=False)
    return np.where(code == 0, total, 0)


def evaluate(ctx: HouseContext, starts: np.ndarray, headings: np.ndarray, members: np.ndarray, window: Window):
    """(reason code, reference order, short length, long length) of implicit candidates.

    ``members`` [m, n]: source item indices in draw order (column 0 the start-room item). The
    reference order (rows of :func:`visit_orders`' permutations, as [m, n] column indices) is the
    shortest order starting at the start-room goal (ties: the first in lexicographic order); it
    takes the path check and the window, and check 5 wants it strictly shorter than every order
    starting elsewhere. short = its teacher length (the best order's), long = the worst order's.
    For n = 2 these are the spec's start -> near -> far and start -> far -> near.
    """
    items = ctx.house.items
    s = np.asarray(starts, dtype=np.int64)
    m = len(s)
    goal = np.array([[items[k].goals[0] for k in row] for row in members], dtype=np.int64).reshape(m, -1)
    n = goal.shape[1]
    code = np.zeros(m, dtype=np.int64)
    for j in range(1, n):
        code[(code == 0) & (ctx.hops[s, goal[:, j]] < 0)] = REASON_CODE[UNREACHABLE]
    hit = goal_on_path(ctx.graph.next_hop, s, goal)
    code = np.where((code == 0) & hit, REASON_CODE[ON_PATH], code)
    states = start_states(ctx.graph, s, headings)
    orders = visit_orders(n)
    n_first = len(orders) // n
    lengths = np.zeros((m, len(orders)), dtype=np.int64)
    todo = np.flatnonzero(code == 0)
    for j in range(n_first):
        lengths[todo, j] = _order_lengths(ctx, s[todo], states[todo], goal[todo][:, orders[j]])
    best = np.argmin(lengths[:, :n_first], axis=1)
    reference = orders[best]
    code[todo] = ctx.path_code(s[todo], np.take_along_axis(goal, reference, axis=1)[todo])
    short = lengths[np.arange(m), best]
    code = np.where((code == 0) & ~window.valid(short), REASON_CODE[WINDOW], code)
    todo = np.flatnonzero(code == 0)
    for j in range(n_first, len(orders)):
        lengths[todo, j] = _order_lengths(ctx, s[todo], states[todo], goal[todo][:, orders[j]])
    other = lengths[:, n_first:].min(axis=1)
    code = np.where((code == 0) & (short >= other), REASON_CODE[NOT_SHORTER], code)
    return code, reference, short, lengths.max(axis=1)


def implicit_task(
    ctx: HouseContext,
    start_item: int,
    members: tuple[int, ...],
    texts: tuple[int, ...],
    short: int,
    long: int,
    region: int,
    name: str,
) -> dict:
    """The task of a valid candidate (no ``instr_id``); ``members`` in the reference order.

    Two subtasks: the first_/second_ keys of docs/reference/formats.md §5; more: ``*_per_subtask`` lists.
    """
    graph, items = ctx.graph, ctx.house.items
    s = items[start_item]
    chosen = [items[k] for k in members]
    state = int(start_states(graph, np.array([s.start]), np.array([s.heading]))[0])
    path, actions = ctx.replay(s.start, state, [c.goals[0] for c in chosen])
    task = {
        "scan": ctx.house.scan,
        "instruction": " ".join(items[k].instruction for k in texts),
        "start_viewpoint": graph.ids[s.start],
        "initial_heading": s.heading,
        "start_region": region,
        "start_region_name": name,
        "paths": [path],
        "trajectories": [actions],
        "short_path_length": short,
        "long_path_length": long,
        "source_path_ids": [c.path_id for c in chosen],
    }
    task.update(subtask_fields(graph, chosen))
    return task


def implicit_tasks(house: House, records: list[tuple]) -> list[dict]:
    """Task dicts of valid candidates (records = (start item, items in reference order, items in sentence order, short, long))."""
    region_of, name_of, _ = house_tables(house)
    ctx = HouseContext(house)
    out = []
    for k, members, texts, short, long in records:
        region = region_of[house.items[k].start]
        out.append(implicit_task(ctx, k, members, texts, short, long, region, name_of[region]))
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
    seen: set[tuple] = set()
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
                drawn, members, texts, code, short, long = lookahead.results[k][position]
                position += 1
                outcome.candidates += 1
                valid = code == 0
                if valid and params.dedupe:
                    key = (items[k].start, items[k].heading, *(items[j].goals[0] for j in drawn))
                    if key in seen:
                        valid, code = False, REASON_CODE[DUPLICATE]
                    seen.add(key)
                walk.consume(valid)
                if not valid:
                    outcome.removed[CODE_REASON[code]] += 1
                    continue
                outcome.records.append((k, members, texts, short, long))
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
        """``lookahead`` fresh candidates per start item: (drawn items, reference-order items, sentence-order items, code, short, long)."""
        items = self.ctx.house.items
        n = self.params.n_subtasks
        draws = []
        for k in keys:
            region = self.region_of[items[k].start]
            for _ in range(self.params.lookahead):
                draws.append((k,) + _draw(self.rngs[k], n, self.ends[region], self.regions, self.ends, region))
        real = [j for j, d in enumerate(draws) if d[1]]
        code = np.full(len(draws), REASON_CODE[SAME_REGION], dtype=np.int64)
        short = np.zeros(len(draws), dtype=np.int64)
        long = np.zeros(len(draws), dtype=np.int64)
        reference = np.tile(np.arange(n), (len(draws), 1))
        if real:
            sel = [draws[j] for j in real]
            starts = np.array([items[d[0]].start for d in sel], dtype=np.int64)
            headings = np.array([items[d[0]].heading for d in sel])
            members = np.array([d[1] for d in sel], dtype=np.int64)
            code[real], reference[real], short[real], long[real] = evaluate(
                self.ctx, starts, headings, members, self.params.window
            )
        out: dict[int, list[tuple]] = {k: [] for k in keys}
        for j, (k, drawn, texts) in enumerate(draws):
            ordered = tuple(drawn[i] for i in reference[j]) if drawn else drawn
            out[k].append((drawn, ordered, texts, int(code[j]), int(short[j]), int(long[j])))
        return out
