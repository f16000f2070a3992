"""Generation of the original VNLA AskNav and NoRoom datasets from houses and graphs (docs/reference/datasets.md §1).

Per house (one process each, seed derived from ``(seed, kind, scan)`` only, so the output does not
depend on the number of workers):

1. Targets and goal viewpoints (:mod:`vnla_tools.tasks.goals`).
2. Start candidates of a target: included graph viewpoints with a region that is none of the
   goals' regions, from which every goal is reachable, whose shortest path to every goal has at
   most ``max_actions - 1`` edges and to the nearest goal (fewest edges) at least ``min_edges``.
3. Candidate order: every (target, start) pair draws a heading offset o and a stride k in
   {1, 5, 7, 11} (coprime with 12); round r = 0..11 offers every pair once with heading step
   (o + r k) mod 12, pairs in a fresh random order per round. So the distinct (target, start)
   pairs are used before any pair is repeated, and a pair never repeats a heading.
4. Candidates are taken in that order, in chunks; the batched teacher computes one trajectory per
   goal; a candidate is valid when every trajectory ends with its stop within ``max_actions``
   actions (VNLA's max_episode_length, 25).
5. Valid candidates fill the house's splits in order. Training houses: ``val_seen``, then
   ``test_seen``, then ``train``; a candidate joins a split only if none of its (start, goal)
   viewpoint pairs is used by another split, so no (scan, start, goal) tuple is shared between
   splits. Validation / test houses fill ``val_unseen`` / ``test_unseen``.

Sizes are *tasks per house* for each split; defaults follow VNLA's per-house rates (total / houses,
docs/reference/datasets.md §1) scaled by ``scale``. A house that runs out of valid candidates yields fewer.
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from vnla_tools.camera import HEADING_COUNT, HEADING_INCREMENT
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import atomic_outputs, dumps_json
from vnla_tools.io.connectivity import NavGraph, parse_connectivity
from vnla_tools.io.dataroot import TASK_SPLITS, DataRoot
from vnla_tools.io.house import read_house
from vnla_tools.io.outputs import check_output_dir
from vnla_tools.nav.sim import BatchSimulator
from vnla_tools.nav.teacher import next_actions
from vnla_tools.tasks.goals import KINDS, HouseLayout, Target, house_layout, house_targets
from vnla_tools.tasks.stats import split_statistics, statistics_csv, statistics_markdown

# VNLA's AskNav sizes: (tasks, houses) per split (docs/reference/datasets.md §1).
VNLA_SIZES = {
    "train": (94_798, 56),
    "val_seen": (4_874, 56),
    "val_unseen": (5_005, 10),
    "test_seen": (4_917, 56),
    "test_unseen": (5_001, 16),
}
# Which scene split's houses feed each task split; seen splits are filled before train.
SPLIT_ROLE = {"val_seen": "train", "test_seen": "train", "train": "train", "val_unseen": "val", "test_unseen": "test"}
ROLE_SPLITS = {"train": ("val_seen", "test_seen", "train"), "val": ("val_unseen",), "test": ("test_unseen",)}
# Default fraction of VNLA's per-house rates (keeps the embedded default world quick; 1.0 = VNLA).
DEFAULT_SCALE = 0.25


def vnla_tasks_per_house(scale: float = DEFAULT_SCALE) -> dict[str, int]:
    """VNLA's tasks per house of each split (train 1693, val_seen 87, ...) times ``scale``, at least 1."""
    if not scale > 0:
        raise DataError("scale must be positive", field="scale")
    return {s: max(1, round(scale * total / houses)) for s, (total, houses) in VNLA_SIZES.items()}


@dataclass(frozen=True)
class TaskRules:
    """Start/length rules: ``max_actions`` = VNLA's max_episode_length; ``min_edges`` to the nearest goal."""

    max_actions: int = 25
    min_edges: int = 2

    def __post_init__(self) -> None:
        if self.max_actions < 2 or self.min_edges < 1:
            raise DataError("need max_actions >= 2 and min_edges >= 1", field="rules")


@dataclass(frozen=True)
class HouseJob:
    """Everything one worker needs to generate one house's tasks of every kind asked for."""

    root: Path
    scan: str
    kinds: tuple[str, ...]
    quotas: tuple[tuple[str, int], ...]  # (split, tasks) in filling order
    seed: int
    rules: TaskRules


@dataclass
class HouseResult:
    """One house's tasks of one kind."""

    scan: str
    kind: str
    items: dict[str, list[dict]]  # split -> tasks without path_id
    targets: int
    exhausted: bool  # ran out of candidates before every quota was met
    input_sha256: str  # hash of the connectivity and house files read


@dataclass
class GenerationResult:
    """What :func:`generate_original_tasks` wrote."""

    files: dict[str, dict[str, Path]]  # kind -> split (or stats_csv, stats_md, manifest) -> file
    counts: dict[str, dict[str, int]]  # kind -> split -> tasks
    requested: dict[str, dict[str, int]]  # kind -> split -> tasks asked for
    houses: dict[str, list[str]]  # split -> scans
    stats: dict[str, str] = field(default_factory=dict)  # kind -> Markdown statistics table


def house_seed(seed: int, kind: str, scan: str) -> np.random.SeedSequence:
    """The generator seed of one house: a function of (seed, kind, scan) only."""
    if seed < 0:
        raise DataError(f"seed must be a non-negative integer, got {seed}", field="seed")
    digest = hashlib.sha256(f"{kind}/{scan}".encode()).digest()
    return np.random.SeedSequence([seed, *(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))])


def path_edges(graph: NavGraph) -> np.ndarray:
    """[n, n] number of edges of the stored shortest path a -> b (``n + 1`` when unreachable)."""
    n = graph.num_viewpoints
    cols = np.broadcast_to(np.arange(n)[None, :], (n, n))
    unreachable = graph.next_hop < 0
    hop = np.where(unreachable, cols, graph.next_hop)
    edges = np.zeros((n, n), dtype=np.int64)
    for _ in range(n + 1):
        new = edges[hop, cols] + 1
        np.fill_diagonal(new, 0)
        new[unreachable] = n + 1
        if np.array_equal(new, edges):
            break
        edges = new
    return edges


def _start_candidates(
    layout: HouseLayout, graph: NavGraph, edges: np.ndarray, target: Target, rules: TaskRules
) -> np.ndarray:
    """Viewpoint indices that may start a task for ``target`` (module docstring, step 2)."""
    to_goals = edges[:, target.goals]
    ok = layout.eligible & np.isfinite(graph.distances[:, target.goals]).all(axis=1)
    for region in target.end_regions:
        ok &= layout.viewpoint_region != region
    ok &= to_goals.max(axis=1) + 1 <= rules.max_actions
    ok &= to_goals.min(axis=1) >= rules.min_edges
    return np.flatnonzero(ok)


# Strides coprime with 12: heading (offset + r * stride) mod 12 visits all 12 headings in 12 rounds.
_HEADING_STRIDES = np.array([1, 5, 7, 11])


def _candidate_order(pair_count: int, rng: np.random.Generator) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Rounds of (pair indices, heading steps) as in the module docstring, step 3."""
    if not pair_count:
        return
    offset = rng.integers(0, HEADING_COUNT, size=pair_count)
    stride = _HEADING_STRIDES[rng.integers(0, len(_HEADING_STRIDES), size=pair_count)]
    for r in range(HEADING_COUNT):
        order = rng.permutation(pair_count)
        yield order, (offset[order] + r * stride[order]) % HEADING_COUNT


def _item(layout: HouseLayout, graph: NavGraph, target: Target, start: int, step: int, trajectories: list) -> dict:
    paths = [graph.path_indices(start, int(g)) for g in target.goals]
    region = int(layout.viewpoint_region[start])
    return {
        "scan": layout.scan,
        "paths": [[graph.ids[v] for v in p] for p in paths],
        "distances": [float(graph.distances[start, g]) for g in target.goals],
        "heading": step * HEADING_INCREMENT,
        "instructions": [target.instruction],
        "object_name": target.object_name,
        "object_indices": list(target.object_indices),
        "end_regions": list(target.end_regions),
        "end_region_name": target.end_region_name,
        "start_region": region,
        "start_region_name": layout.region_name(region),
        "trajectories": trajectories,
    }


class _SplitFiller:
    """Assigns valid candidates to splits, keeping (start, goal) pairs of different splits disjoint."""

    def __init__(self, quotas: tuple[tuple[str, int], ...]) -> None:
        self.quotas = dict(quotas)
        self.order = [s for s, _ in quotas]
        self.items: dict[str, list[dict]] = {s: [] for s in self.order}
        self.pairs: dict[str, set[tuple[int, int]]] = {s: set() for s in self.order}

    @property
    def remaining(self) -> int:
        return sum(self.quotas[s] - len(self.items[s]) for s in self.order)

    def offer(self, pairs: set[tuple[int, int]], make_item: Callable[[], dict]) -> None:
        """Put the candidate in the first split with room whose pairs it may share; else drop it."""
        for split in self.order:
            if len(self.items[split]) >= self.quotas[split]:
                continue
            if any(not pairs.isdisjoint(self.pairs[other]) for other in self.order if other != split):
                continue
            self.items[split].append(make_item())
            self.pairs[split] |= pairs
            return


def generate_house(job: HouseJob) -> list[HouseResult]:
    """One house's tasks of every kind in ``job.kinds`` (module docstring), in that order.

    Each kind draws from its own generator seeded by (job.seed, kind, scan).
    """
    root = DataRoot(job.root)
    graph = parse_connectivity(root.connectivity_file(job.scan), job.scan)
    layout = house_layout(read_house(root.house_file(job.scan)), graph)
    digest = hashlib.sha256()
    for path in (root.connectivity_file(job.scan), root.house_file(job.scan)):
        digest.update(path.read_bytes())
    edges = path_edges(graph)
    sim = BatchSimulator({job.scan: graph})
    return [_generate_kind(job, kind, layout, graph, edges, sim, digest.hexdigest()) for kind in job.kinds]


def _generate_kind(
    job: HouseJob, kind: str, layout: HouseLayout, graph: NavGraph, edges: np.ndarray, sim: BatchSimulator, sha: str
) -> HouseResult:
    targets = house_targets(layout, kind)
    rng = np.random.default_rng(house_seed(job.seed, kind, job.scan))
    pair_target, pair_start = [], []
    for t, target in enumerate(targets):
        starts = _start_candidates(layout, graph, edges, target, job.rules)
        pair_target.append(np.full(len(starts), t, dtype=np.intp))
        pair_start.append(starts)
    pair_target_arr = np.concatenate(pair_target) if targets else np.zeros(0, dtype=np.intp)
    pair_start_arr = np.concatenate(pair_start) if targets else np.zeros(0, dtype=np.intp)
    filler = _SplitFiller(job.quotas)
    chunk_floor = 64
    for order, steps in _candidate_order(len(pair_target_arr), rng):
        position = 0
        while position < len(order) and filler.remaining > 0:
            size = max(chunk_floor, 2 * filler.remaining)
            chunk, chunk_steps = order[position : position + size], steps[position : position + size]
            position += size
            _fill_chunk(
                job.rules,
                layout,
                graph,
                sim,
                targets,
                filler,
                pair_target_arr[chunk],
                pair_start_arr[chunk],
                chunk_steps,
            )
        if filler.remaining <= 0:
            break
    return HouseResult(job.scan, kind, filler.items, len(targets), filler.remaining > 0, sha)


def teacher_rollouts(
    sim: BatchSimulator, starts: np.ndarray, steps: np.ndarray, goals: np.ndarray, max_actions: int
) -> tuple[np.ndarray, np.ndarray]:
    """Batched teacher rollouts in one scan (the simulator's first): start viewpoint index, heading
    step and one goal viewpoint index per episode.

    Returns actions [B, max_actions, 3] (zero after the stop) and the number of actions including the
    stop, -1 for episodes that have not stopped within ``max_actions``. Same actions as
    :func:`vnla_tools.nav.teacher.teacher_trajectory` per episode, without per-episode lists.
    """
    b = len(starts)
    sim.new_episodes_ix(np.zeros(b, dtype=np.intp), starts, steps * HEADING_INCREMENT)
    actions = np.zeros((b, max_actions, 3), dtype=np.int64)
    lengths = np.full(b, -1, dtype=np.int64)
    rows = np.arange(b)
    goal_column = goals.reshape(-1, 1)
    for t in range(max_actions):
        if not len(rows):
            break
        acts = next_actions(sim, goal_column[rows])
        sim.make_actions(acts)
        actions[rows, t] = acts
        stop = np.asarray(~acts.any(axis=1))
        lengths[rows[stop]] = t + 1
        if stop.any():
            sim = sim.select(~stop)
            rows = rows[~stop]
    return actions, lengths


def _fill_chunk(
    rules: TaskRules,
    layout: HouseLayout,
    graph: NavGraph,
    sim: BatchSimulator,
    targets: list[Target],
    filler: _SplitFiller,
    chunk_targets: np.ndarray,
    chunk_starts: np.ndarray,
    chunk_steps: np.ndarray,
) -> None:
    """Teacher trajectories (one per goal) for one chunk of candidates, then offer the valid ones in order."""
    goal_counts = np.array([len(targets[t].goals) for t in chunk_targets.tolist()], dtype=np.intp)
    owner = np.repeat(np.arange(len(chunk_targets)), goal_counts)
    goals = np.concatenate([targets[t].goals for t in chunk_targets.tolist()]) if len(owner) else owner
    actions, lengths = teacher_rollouts(sim, chunk_starts[owner], chunk_steps[owner], goals, rules.max_actions)
    first = np.concatenate([[0], np.cumsum(goal_counts)[:-1]])
    valid = np.logical_and.reduceat(lengths > 0, first) if len(owner) else np.zeros(0, dtype=bool)
    for c in np.flatnonzero(valid).tolist():
        if filler.remaining <= 0:
            return
        t, s, h = int(chunk_targets[c]), int(chunk_starts[c]), int(chunk_steps[c])
        target = targets[t]
        episodes = range(first[c], first[c] + goal_counts[c])
        pairs = {(s, int(g)) for g in target.goals}

        def make_item(target: Target = target, s: int = s, h: int = h, episodes: range = episodes) -> dict:
            return _item(layout, graph, target, s, h, [actions[e, : lengths[e]].tolist() for e in episodes])

        filler.offer(pairs, make_item)


def house_jobs(
    root: DataRoot,
    kinds: Iterable[str],
    tasks_per_house: dict[str, int],
    seed: int,
    rules: TaskRules,
) -> list[HouseJob]:
    """One job per house of the train/val/test scene splits, in (role, scan) order."""
    kinds = tuple(kinds)
    for kind in kinds:
        if kind not in KINDS:
            raise DataError(f"unknown task kind '{kind}' (expected {', '.join(KINDS)})", field="kinds")
    jobs = []
    for role, splits in ROLE_SPLITS.items():
        quotas = tuple((s, int(tasks_per_house[s])) for s in splits)
        for scan in sorted(root.split_scans(role)):
            jobs.append(HouseJob(root.path, scan, kinds, quotas, seed, rules))
    return jobs


def run_jobs(jobs: list[HouseJob], workers: int | None = None, progress: bool = True) -> list[HouseResult]:
    """Run house jobs, in ``workers`` processes (default: all cores); results in job order."""
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise DataError("workers must be at least 1", field="workers")
    with tqdm(total=len(jobs), desc="gen-tasks", unit="house", disable=not progress, file=sys.stderr) as bar:
        if workers == 1 or len(jobs) <= 1:
            results = []
            for job in jobs:
                results.extend(generate_house(job))
                bar.update()
            return results
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
            futures = [pool.submit(generate_house, job) for job in jobs]
            for future in as_completed(futures):
                future.result()  # a worker's error surfaces at once
                bar.update()
            return [r for f in futures for r in f.result()]


def assemble(results: list[HouseResult], kind: str) -> dict[str, list[dict]]:
    """Concatenate one kind's house results per split (scan order) and number path_id 1..N over splits."""
    per_split: dict[str, list[dict]] = {s: [] for s in TASK_SPLITS}
    for result in sorted((r for r in results if r.kind == kind), key=lambda r: r.scan):
        for split, items in result.items.items():
            per_split[split].extend(items)
    next_id = 1
    for split in TASK_SPLITS:
        for item in per_split[split]:
            item["path_id"] = next_id
            next_id += 1
    return per_split


def check_sizes(tasks_per_house: dict[str, int]) -> dict[str, int]:
    """Validate a tasks-per-house mapping (every split, non-negative integers)."""
    unknown = sorted(set(tasks_per_house) - set(TASK_SPLITS))
    if unknown:
        raise DataError(f"unknown split '{unknown[0]}' in sizes (expected {', '.join(TASK_SPLITS)})", field="sizes")
    out = {}
    for split in TASK_SPLITS:
        value = tasks_per_house.get(split)
        if value is None or isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise DataError(f"tasks per house for '{split}' must be a non-negative integer", field="sizes")
        out[split] = value
    return out


def kind_files(root: DataRoot, kind: str) -> dict[str, Path]:
    """Every file one kind writes: the five task files, ``stats_csv``, ``stats_md`` and ``manifest``."""
    files: dict[str, Path] = {split: root.task_file(kind, split) for split in TASK_SPLITS}
    folder = root.task_file(kind, "train").parent
    files["stats_csv"] = folder / f"{kind}_stats.csv"
    files["stats_md"] = folder / f"{kind}_stats.md"
    files["manifest"] = folder / f"{kind}_manifest.json"
    return files


def _manifest(
    kind: str, seed: int, tasks_per_house: dict[str, int], rules: TaskRules, results: list[HouseResult]
) -> dict:
    from vnla_tools import __version__

    return {
        "kind": kind,
        "seed": seed,
        "tasks_per_house": tasks_per_house,
        "rules": {"max_actions": rules.max_actions, "min_edges": rules.min_edges},
        "tool_version": __version__,
        "inputs_sha256": {r.scan: r.input_sha256 for r in sorted(results, key=lambda r: r.scan)},
        "exhausted_houses": sorted(r.scan for r in results if r.exhausted),
        "targets_per_house": {r.scan: r.targets for r in sorted(results, key=lambda r: r.scan)},
    }


def write_kind(
    root: DataRoot,
    kind: str,
    per_split: dict[str, list[dict]],
    stats: pd.DataFrame,
    manifest: dict,
) -> dict[str, Path]:
    """Write one kind's task files, statistics and manifest together (all appear or none)."""
    files = kind_files(root, kind)
    texts = {split: dumps_json(per_split[split]) for split in TASK_SPLITS}
    texts["stats_csv"] = statistics_csv(stats)
    texts["stats_md"] = statistics_markdown(stats, f"{kind} datasets")
    texts["manifest"] = dumps_json(manifest)
    names = list(files)
    with atomic_outputs([files[n] for n in names]) as temps:
        for name, tmp in zip(names, temps):
            tmp.write_text(texts[name], encoding="utf-8")
    return files


def generate_original_tasks(
    root: DataRoot,
    seed: int = 0,
    kinds: Iterable[str] = KINDS,
    tasks_per_house: dict[str, int] | None = None,
    rules: TaskRules = TaskRules(),
    workers: int | None = None,
    progress: bool = True,
    out: str | Path | None = None,
) -> GenerationResult:
    """Generate and write the original AskNav / NoRoom datasets of a data root (module docstring).

    ``tasks_per_house`` maps every split to the tasks wanted from each of its houses (default
    :func:`vnla_tasks_per_house`); ``workers`` defaults to all cores. ``out`` is a folder laid out
    like a data root that receives ``<kind>/`` (default: ``root`` itself).
    """
    target = DataRoot(Path(out)) if out is not None else root
    check_output_dir(target.path, what="task output folder")
    kinds = list(dict.fromkeys(kinds))
    if not kinds:
        raise DataError("no task kind asked for", field="kinds")
    if seed < 0:
        raise DataError(f"seed must be a non-negative integer, got {seed}", field="seed")
    sizes = check_sizes(dict(tasks_per_house) if tasks_per_house is not None else vnla_tasks_per_house())
    jobs = house_jobs(root, kinds, sizes, seed, rules)
    results = run_jobs(jobs, workers, progress)
    houses = {split: sorted(root.split_scans(SPLIT_ROLE[split])) for split in TASK_SPLITS}
    result = GenerationResult(files={}, counts={}, requested={}, houses=houses)
    for kind in kinds:
        mine = [r for r in results if r.kind == kind]
        per_split = assemble(mine, kind)
        requested = {split: sizes[split] * len(houses[split]) for split in TASK_SPLITS}
        stats = split_statistics(per_split, {s: len(h) for s, h in houses.items()}, requested)
        result.files[kind] = write_kind(target, kind, per_split, stats, _manifest(kind, seed, sizes, rules, mine))
        result.counts[kind] = {split: len(per_split[split]) for split in TASK_SPLITS}
        result.requested[kind] = requested
        result.stats[kind] = statistics_markdown(stats, f"{kind} datasets")
    return result


def parse_sizes(text: str | None, scale: float = DEFAULT_SCALE) -> dict[str, int]:
    """``train=400,val_seen=20`` (tasks per house) over the defaults of :func:`vnla_tasks_per_house`."""
    sizes = vnla_tasks_per_house(scale)
    for part in (text or "").split(","):
        if not part.strip():
            continue
        split, sep, value = part.partition("=")
        split = split.strip()
        if not sep or split not in sizes:
            raise DataError(
                f"bad size '{part}': expected SPLIT=N with SPLIT one of {', '.join(TASK_SPLITS)}", field="sizes"
            )
        try:
            sizes[split] = int(value)
        except ValueError:
            raise DataError(f"bad size '{part}': N must be an integer", field="sizes") from None
    return check_sizes(sizes)
