"""Load all real navigation graphs with all-pairs shortest paths: vnla vs networkx, same run.

Both sides start from the connectivity JSON files and end with all-pairs distances and paths:

- vnla: ``load_graphs(root)`` = read + ``json.loads`` + validation + edge building + scipy all-pairs
  Dijkstra (distances and next-hop matrices) for every scan.
- networkx: read + ``json.loads`` (timed the same way) + ``nx.Graph`` built from the same parsed edges
  (taken from the vnla graphs, not timed as parsing) + ``dict(nx.all_pairs_dijkstra(G))`` (distances
  and paths) for every scan.

Also printed: the all-pairs step alone on both sides. Usage: ``python benchmarks/graph_load.py [DATA_ROOT]``
(default ``../shared/data``); ``--repeat N`` takes the best of N runs of each side.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import networkx as nx

from vnla_tools.io.connectivity import all_pairs, load_graphs
from vnla_tools.io.dataroot import DataRoot

DEFAULT_ROOT = Path(__file__).resolve().parents[2] / "shared" / "data"


def best_of(repeat: int, func) -> tuple[float, object]:
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        result = func()
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", nargs="?", type=Path, default=DEFAULT_ROOT)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    root = DataRoot(args.root)
    scans = root.scans()

    t_vnla, graphs = best_of(args.repeat, lambda: load_graphs(root, scans))
    edges = {s: (g.edges.tolist(), g.edge_lengths.tolist()) for s, g in graphs.items()}

    def parse_json() -> list:
        return [json.loads(root.connectivity_file(s).read_text()) for s in scans]

    def build_nx() -> dict[str, nx.Graph]:
        out = {}
        for scan, (pairs, lengths) in edges.items():
            g = nx.Graph()
            g.add_weighted_edges_from((a, b, w) for (a, b), w in zip(pairs, lengths))
            out[scan] = g
        return out

    t_json, _ = best_of(args.repeat, parse_json)
    t_build, nx_graphs = best_of(args.repeat, build_nx)
    t_nx_apsp, _ = best_of(args.repeat, lambda: {s: dict(nx.all_pairs_dijkstra(g)) for s, g in nx_graphs.items()})
    t_apsp, _ = best_of(args.repeat, lambda: [all_pairs(g.positions, g.adjacency) for g in graphs.values()])

    nodes = sum(int(g.is_node.sum()) for g in graphs.values())
    edges_total = sum(len(p) for p, _ in edges.values())
    t_nx = t_json + t_build + t_nx_apsp
    print(f"scans {len(graphs)}, graph nodes {nodes}, edges {edges_total}, best of {args.repeat}")
    print(f"vnla load_graphs (read+parse+validate+all-pairs):       {t_vnla:8.3f} s")
    print(
        f"networkx (read+parse {t_json:.3f} + build {t_build:.3f} + all_pairs_dijkstra {t_nx_apsp:.3f}): {t_nx:8.3f} s"
    )
    print(f"ratio networkx / vnla, whole load:                       {t_nx / t_vnla:8.1f}x")
    print(f"all-pairs step only: vnla {t_apsp:.3f} s, networkx {t_nx_apsp:.3f} s, ratio {t_nx_apsp / t_apsp:.1f}x")


if __name__ == "__main__":
    main()
