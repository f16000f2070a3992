"""Realism of the synthetic world: per-house viewpoints, mean degree and edge length vs the real graphs.

Usage: python benchmarks/world_realism.py [--real DIR] [--synthetic DIR | --houses N --seed S]
Prints the real and synthetic figures side by side with their ratios (target 0.8..1.25 each) and
whether every synthetic graph is connected; exits 1 when a target is missed.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vnla_tools.io.connectivity import NavGraph, load_graphs
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.house import read_house
from vnla_tools.io.labels import object_index_by_category_mapping
from vnla_tools.world.make import make_world

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data"
LOW, HIGH = 0.8, 1.25


def figures(graphs: dict[str, NavGraph]) -> dict[str, float]:
    """Median included viewpoints per house, mean degree over included viewpoints, edge-length quantiles."""
    counts = [int(g.included.sum()) for g in graphs.values()]
    degrees = np.concatenate([g.adjacency.sum(axis=1)[g.included] for g in graphs.values()])
    lengths = np.concatenate([g.edge_lengths for g in graphs.values()])
    return {
        "houses": len(graphs),
        "viewpoints (included)": int(sum(counts)),
        "viewpoints per house, median": float(np.median(counts)),
        "viewpoints per house, min": float(np.min(counts)),
        "viewpoints per house, max": float(np.max(counts)),
        "mean degree": float(degrees.mean()),
        "edge length median (m)": float(np.median(lengths)),
        "edge length 10th pct (m)": float(np.percentile(lengths, 10)),
        "edge length 90th pct (m)": float(np.percentile(lengths, 90)),
    }


def labels_present(root: Path) -> int:
    """How many of the 289 accepted labels have at least one object in the world's houses."""
    index = object_index_by_category_mapping()
    seen: set[int] = set()
    data = DataRoot(Path(root))
    for scan in data.scans():
        house = read_house(data.house_file(scan))
        mapping = house.categories["category_mapping_index"].to_numpy()
        seen.update(index[int(c)] for c in mapping[house.objects["category"].to_numpy()] if int(c) in index)
    return len(seen)


def connected(graph: NavGraph) -> bool:
    inc = np.flatnonzero(graph.included)
    return bool(np.isfinite(graph.distances[np.ix_(inc, inc)]).all())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=Path, default=REAL)
    parser.add_argument("--synthetic", type=Path, default=None)
    parser.add_argument("--houses", type=int, default=90)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    real = load_graphs(args.real)
    with tempfile.TemporaryDirectory() as tmp:
        root = args.synthetic
        if root is None:
            start = time.perf_counter()
            root = make_world(Path(tmp) / "world", houses=args.houses, seed=args.seed)
            print(f"generated {args.houses} houses (seed {args.seed}) in {time.perf_counter() - start:.1f} s")
        synthetic = load_graphs(root)
        ours, theirs = figures(synthetic), figures(real)
        all_connected = all(connected(g) for g in synthetic.values())
        present = labels_present(root)
    print(f"{'figure':32s} {'real':>10s} {'synthetic':>10s} {'ratio':>7s}")
    for key in theirs:
        ratio = ours[key] / theirs[key] if theirs[key] else float("nan")
        print(f"{key:32s} {theirs[key]:10.3f} {ours[key]:10.3f} {ratio:7.3f}")
    print(f"every synthetic graph connected: {all_connected}")
    print(f"accepted object labels present in the synthetic houses: {present}/289")
    checked = ("viewpoints per house, median", "mean degree", "edge length median (m)")
    ok = all_connected and all(LOW <= ours[k] / theirs[k] <= HIGH for k in checked)
    print(f"targets ({', '.join(checked)} within {LOW}..{HIGH}): {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
