"""Env-steps per second of BatchSimulator's array interface vs a per-episode pure-Python simulator.

Both replay the same pre-generated random valid actions (turns, looks, stays and moves to a random
navigable index) over the real graphs, at batch sizes 1, 100 and 1000, measured in the same run.
The baseline is the straightforward implementation: one simulator object per batch slot, each
recomputing its navigable list (filter, atan2, sort) in Python after every action.

Columns: ``array steps/s`` times ``make_actions`` alone (the state moves; navigable records are
gathered on first access); ``+ read arrays`` also fetches every array attribute after each step,
the most an environment can ask for. ``ratio`` and ``ratio(read)`` divide them by the baseline.

    python benchmarks/sim_speed.py [--data DIR] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from vnla_tools.dataroot import resolve_data_root
from vnla_tools.io.connectivity import NavGraph, load_graphs
from vnla_tools.nav.sim import CANDIDATE_COS, BatchSimulator
from vnla_tools.nav.teacher import teacher_trajectories_batch, teacher_trajectory

INC = math.pi / 6


class PyScan:
    """A scan as plain Python lists: float32 positions and included unobstructed neighbours."""

    def __init__(self, graph: NavGraph) -> None:
        self.pos = [tuple(float(c) for c in p) for p in graph.positions.astype(np.float32)]
        self.neighbours = [np.flatnonzero(row).tolist() for row in graph.adjacency]


class PyEpisode:
    """One MatterSim-style episode in plain Python (the baseline): its list is rebuilt every action."""

    def __init__(self, scan: PyScan, viewpoint: int, heading_step: int) -> None:
        self.pos, self.neighbours = scan.pos, scan.neighbours
        self.vp, self.hstep, self.level, self.step = viewpoint, heading_step, 1, 0
        self.nav = self._navigable()

    def _navigable(self) -> list[tuple[int, float, float, float]]:
        h, e = self.hstep * INC, (self.level - 1) * INC
        cx, cy = math.sin(h), math.cos(h)
        px, py, pz = self.pos[self.vp]
        found = []
        for j in self.neighbours[self.vp]:
            qx, qy, qz = self.pos[j]
            dx, dy, dz = qx - px, qy - py, qz - pz
            horiz = math.hypot(dx, dy)
            dot = dx * cx + dy * cy
            if horiz == 0 or dot / horiz < CANDIDATE_COS:
                continue
            rh = math.atan2(dx * cy - dy * cx, dot)
            re = math.atan2(dz, horiz) - e
            found.append((math.sqrt(rh * rh + re * re), j, rh, re, math.sqrt(dx * dx + dy * dy + dz * dz)))
        found.sort()
        return [(self.vp, 0.0, 0.0, 0.0)] + [(j, rh, re, d) for _, j, rh, re, d in found]

    def make_action(self, index: int, dh: int, de: int) -> None:
        if not 0 <= index < len(self.nav):
            raise ValueError("navigable index out of range")
        self.vp = self.nav[index][0]
        self.hstep = (self.hstep + (dh > 0) - (dh < 0)) % 12
        self.level = min(max(self.level + (de > 0) - (de < 0), 0), 2)
        self.step += 1
        self.nav = self._navigable()


def starts(
    graphs: dict[str, NavGraph], batch: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    scans = list(graphs)
    scan_ix = rng.integers(len(scans), size=batch)
    vps = np.array([rng.choice(np.flatnonzero(graphs[scans[s]].included)) for s in scan_ix])
    return scan_ix, vps, rng.integers(12, size=batch)


def random_actions(sim: BatchSimulator, steps: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Roll the simulator once with random valid actions and return them (replayed by both timers)."""
    moves = np.array([[0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [0, 0, 0]])
    out = []
    for _ in range(steps):
        kind = rng.integers(6, size=sim.batch_size)
        u = rng.random(sim.batch_size)
        acts = moves[np.minimum(kind, 4)].copy()
        can_move = (kind == 5) & (sim.nav_count > 1)
        acts[can_move, 0] = 1 + (u[can_move] * (sim.nav_count[can_move] - 1)).astype(np.int64)
        sim.make_actions(acts)
        out.append(acts)
    return out


def time_array(sim: BatchSimulator, start: tuple, actions: list[np.ndarray], read: bool) -> float:
    """Seconds to replay ``actions``; ``read`` also fetches every array attribute after each step."""
    sim.new_episodes_ix(start[0], start[1], start[2] * INC)
    t0 = time.perf_counter()
    if read:
        for a in actions:
            sim.make_actions(a)
            _ = (  # reads every array
                sim.viewpoint_ix,
                sim.view_index,
                sim.heading,
                sim.elevation,
                sim.nav_ix,
                sim.nav_count,
                sim.nav_mask,
                sim.nav_rel_heading,
                sim.nav_rel_elevation,
                sim.nav_rel_distance,
            )
    else:
        for a in actions:
            sim.make_actions(a)
    return time.perf_counter() - t0


def time_python(scans: list[PyScan], start: tuple, actions: list[list]) -> tuple[float, list[int]]:
    """Seconds for the per-episode baseline to replay ``actions``, and its final viewpoints."""
    episodes = [PyEpisode(scans[s], int(v), int(h)) for s, v, h in zip(*start)]
    t0 = time.perf_counter()
    for step in actions:
        for episode, (index, dh, de) in zip(episodes, step):
            episode.make_action(index, dh, de)
    return time.perf_counter() - t0, [e.vp for e in episodes]


def teacher_tasks(graphs: dict[str, NavGraph], n: int, rng: np.random.Generator) -> tuple[list, list, list, list]:
    """``n`` random (scan, start, heading, [goals]) tasks with 1-3 reachable goals each."""
    scans, starts_, headings, goal_sets = [], [], [], []
    names = list(graphs)
    while len(scans) < n:
        g = graphs[names[rng.integers(len(names))]]
        nodes = np.flatnonzero(g.is_node)
        start = int(rng.choice(nodes))
        reach = nodes[np.isfinite(g.distances[start, nodes]) & (nodes != start)]
        if not len(reach):
            continue
        goals = rng.choice(reach, size=min(len(reach), int(rng.integers(1, 4))), replace=False)
        scans.append(g.scan)
        starts_.append(g.ids[start])
        headings.append(float(rng.integers(12)) * INC)
        goal_sets.append([[g.ids[i] for i in goals]])
    return scans, starts_, headings, goal_sets


def time_teacher(
    graphs: dict[str, NavGraph], sim: BatchSimulator, n: int, n_single: int, rng: np.random.Generator
) -> None:
    """Teacher rollouts per second: one batch vs one call per trajectory (same tasks, same results)."""
    scans, starts_, headings, goal_sets = teacher_tasks(graphs, n, rng)
    t0 = time.perf_counter()
    batch = teacher_trajectories_batch(sim, scans, starts_, headings, goal_sets)
    t_batch = time.perf_counter() - t0
    t0 = time.perf_counter()
    single = [teacher_trajectory(graphs[scans[i]], starts_[i], headings[i], goal_sets[i][0]) for i in range(n_single)]
    t_single = time.perf_counter() - t0
    t0 = time.perf_counter()
    reused = [
        teacher_trajectories_batch(
            sim, scans[i : i + 1], starts_[i : i + 1], headings[i : i + 1], goal_sets[i : i + 1]
        )[0]
        for i in range(n_single)
    ]
    t_reused = time.perf_counter() - t0
    if single != batch[:n_single] or reused != single:
        raise SystemExit("batched and one-by-one teacher rollouts disagree")
    actions = sum(len(a) for a, _ in batch)
    print(
        f"teacher: {n} rollouts ({actions} actions) in one batch: {n / t_batch:,.0f} rollouts/s; "
        f"one by one: {n_single / t_single:,.0f} rollouts/s (teacher_trajectory), "
        f"{n_single / t_reused:,.0f} rollouts/s (reused simulator); "
        f"batch speed-up {t_single / n_single * n / t_batch:.0f}x / {t_reused / n_single * n / t_batch:.0f}x"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--teacher", type=int, default=20000, help="teacher rollouts in the batch timing")
    args = parser.parse_args()
    graphs = load_graphs(resolve_data_root(args.data))
    t0 = time.perf_counter()
    sim = BatchSimulator(graphs)
    print(
        f"{len(graphs)} scans, {sum(g.num_viewpoints for g in graphs.values())} viewpoints, K = {sim.K}; "
        f"tables built in {time.perf_counter() - t0:.2f} s"
    )
    rng = np.random.default_rng(args.seed)
    py_scans = [PyScan(graphs[s]) for s in sim.scans]
    plan = {1: (20000, 5000), 100: (4000, 100), 1000: (1000, 20)}  # batch -> (array steps, baseline steps)
    print(
        f"{'batch':>6} {'array steps/s':>14} {'+ read arrays':>14} {'python steps/s':>15} {'ratio':>7} {'ratio(read)':>12}"
    )
    for batch, (steps, base_steps) in plan.items():
        start = starts(graphs, batch, rng)
        sim.new_episodes_ix(start[0], start[1], start[2] * INC)
        actions = random_actions(sim, steps, rng)
        plain = [a.tolist() for a in actions[:base_steps]]
        best = [math.inf, math.inf, math.inf]
        for _ in range(args.repeats):  # interleaved, best of each: fairer on a shared machine
            best[0] = min(best[0], time_array(sim, start, actions, read=False))
            best[1] = min(best[1], time_array(sim, start, actions, read=True))
            seconds, final = time_python(py_scans, start, plain)
            best[2] = min(best[2], seconds)
        sim.new_episodes_ix(start[0], start[1], start[2] * INC)
        for a in actions[:base_steps]:
            sim.make_actions(a)
        if final != sim.viewpoint_ix.tolist():
            raise SystemExit("baseline and BatchSimulator disagree")
        fast, fast_read, slow = steps * batch / best[0], steps * batch / best[1], base_steps * batch / best[2]
        print(
            f"{batch:>6} {fast:>14,.0f} {fast_read:>14,.0f} {slow:>15,.0f} {fast / slow:>6.1f}x {fast_read / slow:>11.1f}x"
        )
    time_teacher(graphs, sim, args.teacher, 200, rng)


if __name__ == "__main__":
    main()
