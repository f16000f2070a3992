"""Connectivity graphs: all-pairs paths equal networkx Dijkstra on real scans; malformed files fail cleanly."""

from __future__ import annotations

import json

import networkx as nx
import numpy as np
import pytest

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import load_graphs, parse_connectivity


def viewpoint_counts(real_root) -> dict[str, int]:
    counts = {}
    for path in sorted((real_root / "connectivity").glob("*_connectivity.json")):
        counts[path.name[: -len("_connectivity.json")]] = len(json.loads(path.read_text()))
    return counts


@pytest.fixture(scope="module")
def test_scans(real_root) -> list[str]:
    counts = viewpoint_counts(real_root)
    assert len(counts) == 90
    by_size = sorted(counts, key=lambda s: (counts[s], s))
    return [by_size[0], by_size[1], by_size[len(by_size) // 2], "17DRP5sb8fy", by_size[-1]]


def networkx_graph(path) -> nx.Graph:
    """Edges straight from the JSON, independently of the project's parser."""
    items = json.loads(path.read_text())
    graph = nx.Graph()
    for i, item in enumerate(items):
        if not item["included"]:
            continue
        for j, free in enumerate(item["unobstructed"]):
            if free and j != i and items[j]["included"]:
                a = np.array(item["pose"])[[3, 7, 11]]
                b = np.array(items[j]["pose"])[[3, 7, 11]]
                graph.add_edge(i, j, weight=float(np.linalg.norm(a - b)))
    return graph


def test_smallest_and_largest_are_covered(test_scans, real_root):
    counts = viewpoint_counts(real_root)
    assert counts[test_scans[0]] == min(counts.values()) == 8
    assert counts[test_scans[-1]] == max(counts.values())


def test_distances_and_paths_equal_networkx(real_root, test_scans):
    graphs = load_graphs(real_root, test_scans)
    rng = np.random.default_rng(0)
    for scan in test_scans:
        graph = graphs[scan]
        reference = networkx_graph(real_root / "connectivity" / f"{scan}_connectivity.json")
        n = graph.num_viewpoints
        assert set(reference.nodes) == set(np.nonzero(graph.is_node)[0].tolist())
        assert {tuple(sorted(e)) for e in reference.edges} == {tuple(e) for e in graph.edges.tolist()}
        expected = np.full((n, n), np.inf)
        np.fill_diagonal(expected, 0.0)
        for a, lengths in nx.all_pairs_dijkstra_path_length(reference):
            for b, d in lengths.items():
                expected[a, b] = d
        np.testing.assert_allclose(graph.distances, expected, rtol=0, atol=1e-9)
        # Every next hop is an edge and lies on a shortest path: all reconstructed paths are valid and shortest.
        weights = np.linalg.norm(graph.positions[:, None] - graph.positions[None], axis=2)
        a, b = np.nonzero(np.isfinite(graph.distances) & ~np.eye(n, dtype=bool))
        hop = graph.next_hop[a, b]
        assert graph.adjacency[a, hop].all()
        np.testing.assert_allclose(weights[a, hop] + graph.distances[hop, b], graph.distances[a, b], atol=1e-9)
        assert (graph.next_hop[~np.isfinite(graph.distances)] == -1).all()
        nodes = sorted(reference.nodes)
        for _ in range(50):
            s, t = (int(x) for x in rng.choice(nodes, size=2))
            path = graph.path_indices(s, t)
            nx_path = nx.dijkstra_path(reference, s, t)
            assert path[0] == s and path[-1] == t
            ours = sum(weights[u, v] for u, v in zip(path, path[1:]))
            theirs = sum(weights[u, v] for u, v in zip(nx_path, nx_path[1:]))
            assert abs(ours - theirs) < 1e-9
        ids = graph.shortest_path(graph.ids[nodes[0]], graph.ids[nodes[-1]])
        assert ids[0] == graph.ids[nodes[0]] and ids[-1] == graph.ids[nodes[-1]]
        assert graph.distance(graph.ids[nodes[0]], graph.ids[nodes[-1]]) == pytest.approx(
            nx.dijkstra_path_length(reference, nodes[0], nodes[-1]), abs=1e-9
        )


def write_items(tmp_path, items, name="s_connectivity.json"):
    path = tmp_path / name
    path.write_text(json.dumps(items) if not isinstance(items, str) else items)
    return path


def good_items() -> list[dict]:
    poses = [[1, 0, 0, x, 0, 1, 0, 0.0, 0, 0, 1, 1.5, 0, 0, 0, 1] for x in (0.0, 1.0, 2.5)]
    free = [[False, True, False], [True, False, True], [False, True, False]]
    return [
        {
            "image_id": f"{k:032x}",
            "pose": poses[k],
            "included": True,
            "visible": free[k],
            "unobstructed": free[k],
            "height": 1.5,
        }
        for k in range(3)
    ]


def test_small_graph_and_excluded_viewpoint(tmp_path):
    items = good_items()
    graph = parse_connectivity(write_items(tmp_path, items))
    assert graph.distances[0, 2] == pytest.approx(2.5)
    assert graph.shortest_path(graph.ids[0], graph.ids[2]) == graph.ids
    items[1]["included"] = False
    graph = parse_connectivity(write_items(tmp_path, items))
    assert not graph.is_node.any() and np.isinf(graph.distances[0, 2])
    with pytest.raises(DataError):
        graph.shortest_path(graph.ids[0], graph.ids[2])
    with pytest.raises(DataError):
        graph.ix("nope")


@pytest.mark.parametrize(
    "damage, field",
    [
        (lambda items: items[1].pop("pose"), "pose"),
        (lambda items: items[1].__setitem__("pose", [0] * 15), "pose"),
        (lambda items: items[1].__setitem__("pose", ["x"] * 16), "pose"),
        (lambda items: items[2].pop("image_id"), "image_id"),
        (lambda items: items[2].__setitem__("image_id", 5), "image_id"),
        (lambda items: items[0].__setitem__("included", "yes"), "included"),
        (lambda items: items[0].__setitem__("unobstructed", [False, True]), "unobstructed"),
        (lambda items: items[0].__setitem__("unobstructed", [False, True, True]), "unobstructed"),
        (lambda items: items[0].__setitem__("visible", [0, 1, 0]), "visible"),
        (lambda items: items[2].__setitem__("image_id", items[0]["image_id"]), "image_id"),
    ],
)
def test_malformed_items(tmp_path, damage, field):
    items = good_items()
    damage(items)
    with pytest.raises(DataError) as err:
        parse_connectivity(write_items(tmp_path, items))
    assert err.value.field == field and err.value.path.endswith("s_connectivity.json")


@pytest.mark.parametrize("text", ['[{"image_id": ', "{}", "[]", "[1, 2]"])
def test_malformed_json(tmp_path, text):
    with pytest.raises(DataError):
        parse_connectivity(write_items(tmp_path, text))


def test_unknown_scan(real_root):
    with pytest.raises(DataError):
        load_graphs(real_root, ["noSuchScan"])
