"""Speed of ``vnla gen-mp --type explicit`` against a straightforward per-candidate script.

Usage: ``python benchmarks/gen_mp_speed.py [--data DIR] [--sample 200] [--workers 1] [--all-splits]``

1. Data: ``--data`` or a cached 90-house synthetic world (``make_world`` + ``generate_original_tasks``
   library calls) in ``$TMPDIR/vnla_bench_mp90``, built on first use.
2. Project: :func:`generate_mp` for the explicit training split (and, with ``--all-splits``, the
   whole explicit dataset) -- timed end to end, files written.
3. Baseline, in the same run: what a straightforward generator script does per candidate pair --
   networkx shortest paths for the path check, then the teacher trajectory simulated one action at a
   time (navigable list rebuilt each step, ``nx.shortest_path`` for the teacher's next hop). It is
   far too slow to run on every candidate, so it runs on ``--sample`` candidates drawn from the
   ones the project evaluated (house order, lexicographic pairs) and its time is extrapolated per
   candidate to the project's candidate count (said so in the output). Its decisions are compared
   with the project's on the sample.
4. Strong baseline, same sample: the same script with every shortest path computed once per scan
   (``nx.all_pairs_dijkstra_path``, timed with it) instead of a fresh ``nx.shortest_path`` at every
   teacher step and path check. Both ratios are printed.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import networkx as nx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from vnla_tools.io.connectivity import NavGraph  # noqa: E402
from vnla_tools.io.dataroot import DataRoot  # noqa: E402
from vnla_tools.tasks.mp_common import GOAL_ADJACENT, REASON_CODE, START_ADJACENT, WINDOW, HouseContext, group_houses  # noqa: E402
from vnla_tools.tasks.mp_explicit import evaluate, explicit_tasks  # noqa: E402
from vnla_tools.tasks.multipriority import MpOptions, generate_mp, load_graphs_for, load_source  # noqa: E402

COS40 = math.cos(math.radians(40))
STEP = math.pi / 6


def bench_root(data: str | None) -> DataRoot:
    """The data root to measure on (built and cached when not given)."""
    if data:
        return DataRoot(Path(data))
    from vnla_tools.tasks.original import generate_original_tasks
    from vnla_tools.world.make import make_world

    path = Path(tempfile.gettempdir()) / "vnla_bench_mp90"
    if not (path / "asknav" / "asknav_train.json").exists():
        print(f"building a 90-house world with original tasks in {path} (once) ...", flush=True)
        make_world(path, houses=90, seed=0, overwrite=True)
        generate_original_tasks(DataRoot(path), seed=0, workers=1, progress=False)
    return DataRoot(path)


class NaiveHouse:
    """A straightforward simulator + teacher over networkx, one action at a time."""

    def __init__(self, graph: NavGraph) -> None:
        self.graph = graph
        self.nx = nx.Graph()
        for a, b in graph.edges:
            self.nx.add_edge(int(a), int(b), weight=float(np.linalg.norm(graph.positions[a] - graph.positions[b])))
        self.pos32 = graph.positions.astype(np.float32).astype(np.float64).tolist()
        self.pos = graph.positions.tolist()
        self.neigh = [list(np.flatnonzero(graph.adjacency[v])) for v in range(graph.num_viewpoints)]

    def navigable(self, v: int, h: float, e: float) -> list[tuple[int, float, float]]:
        cx, cy = math.sin(h), math.cos(h)
        px, py, pz = self.pos32[v]
        out = []
        for j in self.neigh[v]:
            dx, dy, dz = self.pos32[j][0] - px, self.pos32[j][1] - py, self.pos32[j][2] - pz
            horiz = math.hypot(dx, dy)
            dot = dx * cx + dy * cy
            if horiz == 0 or dot / horiz < COS40:
                continue
            rel_h = math.atan2(dx * cy - dy * cx, dot)
            rel_e = math.atan2(dz, horiz) - e
            out.append((math.sqrt(rel_h * rel_h + rel_e * rel_e), int(j), rel_h, rel_e))
        out.sort(key=lambda t: t[0])
        return [(v, 0.0, 0.0)] + [(j, rh, re) for _, j, rh, re in out]

    def path(self, a: int, b: int) -> list[int]:
        return nx.shortest_path(self.nx, a, b, weight="weight")

    def teacher(self, v: int, step: int, level: int, goal: int) -> tuple[int, int, int]:
        if v == goal:
            return (0, 0, 0)
        nxt = self.path(v, goal)[1]
        h, e = step * STEP, (level - 1) * STEP
        nav = self.navigable(v, h, e)
        for i, (j, rel_h, rel_e) in enumerate(nav[1:], start=1):
            if j == nxt:
                if rel_h > STEP:
                    return (0, 1, 0)
                if rel_h < -STEP:
                    return (0, -1, 0)
                if rel_e > STEP and level < 2:
                    return (0, 0, 1)
                if rel_e < -STEP and level > 0:
                    return (0, 0, -1)
                return (i, 0, 0)
        if level == 0:
            return (0, 0, 1)
        if level == 2:
            return (0, 0, -1)
        tau = math.pi / 2 - math.atan2(self.pos[nxt][1] - self.pos32[v][1], self.pos[nxt][0] - self.pos32[v][0])
        tau += 2 * math.pi if tau < 0 else 0
        left = (h > tau and h - tau < math.pi) or (tau > h and tau - h > math.pi)
        return (0, -1, 0) if left else (0, 1, 0)

    def trajectory(self, start: int, heading: float, goals: list[int], cap: int = 499) -> list[tuple[int, int, int]]:
        q = (heading % (2 * math.pi)) / STEP
        step, level, v = (math.floor(q) + (q - math.floor(q) >= 0.5)) % 12, 1, start
        actions, k = [], 0
        for _ in range(cap):
            a = self.teacher(v, step, level, goals[k])
            if a[0]:
                v = self.navigable(v, step * STEP, (level - 1) * STEP)[a[0]][0]
            step = (step + a[1]) % 12
            level = min(2, max(0, level + a[2]))
            actions.append(a)
            if a == (0, 0, 0):
                k += 1
                if k == len(goals):
                    break
        return actions

    def candidate(self, t1, t2) -> int:
        """Reason code (0 = valid) of one explicit candidate, the straightforward way."""
        for g1, g2 in itertools.product(t1.goals, t2.goals):
            if len(self.path(t1.start, g1)) < 3:
                return REASON_CODE[START_ADJACENT]
            if len(self.path(g1, g2)) < 3:
                return REASON_CODE[GOAL_ADJACENT]
            length = len(self.trajectory(t1.start, t1.heading, [g1, g2]))
            if not 10 <= length - 1 <= 50:
                return REASON_CODE[WINDOW]
        return 0


class PrecomputedHouse(NaiveHouse):
    """The same script with every shortest path computed once per scan."""

    def __init__(self, graph: NavGraph) -> None:
        super().__init__(graph)
        self.paths = dict(nx.all_pairs_dijkstra_path(self.nx, weight="weight"))

    def path(self, a: int, b: int) -> list[int]:
        return self.paths[a][b]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=None)
    parser.add_argument("--sample", type=int, default=200, help="baseline candidates (extrapolated)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--all-splits", action="store_true", help="also time the whole explicit dataset")
    args = parser.parse_args()
    root = bench_root(args.data)
    cpu0, wall0 = time.process_time(), time.perf_counter()
    result = generate_mp(root, MpOptions(task_type="explicit", splits=("train",), workers=args.workers), progress=False)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    row = next(r for r in result.stats if r.get("unit") == "train")
    tasks, candidates = result.counts["train"], row["candidates"]
    print(
        f"project: explicit train, {tasks:,} tasks from {candidates:,} candidates in {row['houses']} houses: "
        f"{wall:.1f} s wall ({cpu:.1f} s CPU in this process, workers={args.workers}) -> {tasks / wall:,.0f} tasks/s"
    )

    # Baseline on a sample of the candidates the project evaluated (first candidates of each house).
    path = root.task_file("asknav", "train")
    items = load_source(path, "asknav")
    graphs = load_graphs_for(root, items, path, {})
    houses = group_houses(items, graphs, path)
    rng = np.random.default_rng(0)
    per_house = max(1, args.sample // len(houses))
    sample = []
    for house in houses:
        n = len(house.items)
        pairs = list(itertools.islice(itertools.combinations(range(n), 2), 4000))
        picks = rng.choice(len(pairs), size=min(per_house, len(pairs)), replace=False)
        sample.append((house, [pairs[p] for p in sorted(picks)]))
    agree = agree_strong = total = 0
    base_time = base_cpu = strong_time = strong_cpu = setup_wall = setup_cpu = 0.0
    for house, pairs in sample:
        t, c = time.perf_counter(), time.process_time()
        naive = NaiveHouse(house.graph)
        base = [naive.candidate(house.items[i], house.items[j]) for i, j in pairs]
        base_time += time.perf_counter() - t
        base_cpu += time.process_time() - c
        t, c = time.perf_counter(), time.process_time()
        pre = PrecomputedHouse(house.graph)
        setup_wall += time.perf_counter() - t
        setup_cpu += time.process_time() - c
        t, c = time.perf_counter(), time.process_time()
        strong = [pre.candidate(house.items[i], house.items[j]) for i, j in pairs]
        strong_time += time.perf_counter() - t
        strong_cpu += time.process_time() - c
        mine = evaluate(HouseContext(house), np.array(pairs), _window())
        agree += int(sum(int(a == b) for a, b in zip(base, mine.tolist())))
        agree_strong += int(sum(int(a == b) for a, b in zip(strong, mine.tolist())))
        total += len(pairs)
    per_candidate = base_time / total
    estimate = per_candidate * candidates
    estimate_cpu = base_cpu / total * candidates
    # A straightforward script also writes the file: json.dumps(indent=4, sort_keys=True) per task.
    house = sample[0][0]
    built = explicit_tasks(house, _valid(house, 300))
    t, c = time.perf_counter(), time.process_time()
    json.dumps(built, indent=4, sort_keys=True)
    write_wall = (time.perf_counter() - t) / len(built) * tasks
    write_cpu = (time.process_time() - c) / len(built) * tasks
    print(
        f"baseline: {total} sampled candidates in {base_time:.1f} s wall ({base_cpu:.1f} s CPU) = "
        f"{per_candidate * 1e3:.1f} ms per candidate; extrapolated to {candidates:,} candidates: "
        f"{estimate:,.0f} s wall, {estimate_cpu:,.0f} s CPU, plus json.dumps(indent=4) of {tasks:,} tasks "
        f"{write_wall:,.0f} s wall (sampled on {len(built)} tasks; not run in full: extrapolated)"
    )
    print(f"baseline agrees with the project on {agree}/{total} sampled candidates")
    # The strong baseline's per-scan path tables serve every candidate of the scan: their cost is
    # counted once per house of the project's run, the candidate checks per candidate.
    n_houses = len(sample)
    strong_estimate = strong_time / total * candidates + setup_wall / n_houses * row["houses"]
    strong_estimate_cpu = strong_cpu / total * candidates + setup_cpu / n_houses * row["houses"]
    print(
        f"strong baseline (paths precomputed once per scan): {total} sampled candidates in {strong_time:.1f} s wall "
        f"({strong_cpu:.1f} s CPU) plus {setup_wall:.1f} s wall ({setup_cpu:.1f} s CPU) of path tables for {n_houses} "
        f"houses; extrapolated: {strong_estimate:,.0f} s wall, {strong_estimate_cpu:,.0f} s CPU; agrees with the "
        f"project on {agree_strong}/{total}"
    )
    print(
        f"speed-up end to end: {(estimate + write_wall) / wall:,.0f}x wall, {(estimate_cpu + write_cpu) / max(cpu, 1e-9):,.0f}x CPU; "
        f"candidate checks alone vs the project's whole run: {estimate / wall:,.0f}x wall, {estimate_cpu / max(cpu, 1e-9):,.0f}x CPU "
        f"(target >= 20x; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)"
    )
    print(
        f"speed-up vs the strong baseline end to end: {(strong_estimate + write_wall) / wall:,.1f}x wall, "
        f"{(strong_estimate_cpu + write_cpu) / max(cpu, 1e-9):,.1f}x CPU; candidate checks alone: "
        f"{strong_estimate / wall:,.1f}x wall"
    )
    if args.all_splits:
        wall0 = time.perf_counter()
        full = generate_mp(root, MpOptions(task_type="explicit", workers=args.workers), progress=False)
        wall = time.perf_counter() - wall0
        print(
            f"whole explicit dataset (all splits, {sum(full.counts.values()):,} tasks): {wall:.1f} s wall "
            f"(target < 180 s; machine load average {os.getloadavg()[0]:.1f})"
        )


def _valid(house, count: int) -> list[tuple]:
    """The first ``count`` valid candidates of a house (to build sample tasks)."""
    from vnla_tools.tasks.mp_explicit import ExplicitParams, explicit_house

    return explicit_house(house, ExplicitParams(cap=count), "bench").records


def _window():
    from vnla_tools.tasks.mp_common import window_for

    return window_for("explicit", 2, None, None)


if __name__ == "__main__":
    main()
