"""Generation and feature-read speed of the synthetic world against the issue's budgets.

Usage: python benchmarks/world_speed.py [--houses 90] [--seed 0]
Times make_world for ``--houses`` houses (budget 300 s) and for the embedded default (budget 120 s),
reports the size on disk (budget 300 MB for 90 houses) and the time of ``store.features`` for batches
of 100 views at D = 2048, and prints each budget / measured ratio (> 1 = within budget).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vnla_tools.io.connectivity import load_graphs
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.features import open_feature_store
from vnla_tools.world import default
from vnla_tools.world.make import make_world


def _size_mb(root: Path) -> float:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 2**20


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--houses", type=int, default=90)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        world = make_world(Path(tmp) / "world", houses=args.houses, seed=args.seed)
        gen = time.perf_counter() - start
        size = _size_mb(world)
        rows.append((f"make_world {args.houses} houses (s)", 300.0, gen))
        rows.append((f"size on disk {args.houses} houses (MB)", 300.0, size))
        start = time.perf_counter()
        default.ensure_default_world(Path(tmp) / "cache", announce=False)
        rows.append((f"default world {default.DEFAULT_HOUSES} houses (s)", 120.0, time.perf_counter() - start))
        root = DataRoot(world)
        store = open_feature_store(root)
        graphs = load_graphs(root)
        rng = np.random.default_rng(0)
        names = np.array(sorted(graphs))
        batches = []
        for _ in range(100):
            scans = names[rng.integers(0, len(names), 100)]
            vps = np.array([rng.integers(0, graphs[s].num_viewpoints) for s in scans])
            batches.append((scans, vps, rng.integers(0, 36, 100)))
        start = time.perf_counter()
        for batch in batches:
            store.features(*batch)
        per_batch = (time.perf_counter() - start) / len(batches) * 1000
    print(f"{'measure':40s} {'budget':>8s} {'measured':>9s} {'ratio':>7s}")
    for name, budget, value in rows:
        print(f"{name:40s} {budget:8.1f} {value:9.1f} {budget / value:7.2f}")
    print(f"store.features, batch of 100 views, D={store.dim}: {per_batch:.2f} ms")
    return 0 if all(value <= budget for _, budget, value in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
