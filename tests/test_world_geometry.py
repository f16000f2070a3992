"""Geometry helpers of the generator: Gabriel graphs, sight lines through openings, floor plans."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components

from vnla_tools.world.layout import MIN_ROOM_SIDE_M, make_layout, squarify
from vnla_tools.world.priors import load_priors
from vnla_tools.world.viewpoints import crosses_opening, gabriel_graph, place_viewpoints


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 25), st.integers(0, 10_000))
def test_gabriel_graph_is_connected_and_symmetric(k: int, seed: int) -> None:
    points = np.random.default_rng(seed).uniform(0, 10, size=(k, 2))
    graph = gabriel_graph(points)
    assert (graph == graph.T).all() and not graph.diagonal().any()
    assert connected_components(graph, directed=False)[0] == 1


def test_crosses_opening() -> None:
    door = np.array([[0.0, 1.0], [0.0, 2.0]])  # opening in the wall x = 0 between y = 1 and 2
    p = np.array([[-1.0, 1.5], [-1.0, 0.0], [-1.0, 1.5], [0.5, 1.5]])
    q = np.array([[1.0, 1.5], [1.0, 0.0], [1.0, 3.6], [1.0, 1.5]])
    assert crosses_opening(p, q, door).tolist() == [True, False, False, False]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.5, 40.0), min_size=1, max_size=30))
def test_squarify_tiles_the_box_in_proportion(areas: list[float]) -> None:
    boxes = np.array(squarify((0.0, 0.0, 12.0, 8.0), areas))
    got = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    assert np.isclose(got.sum(), 96.0)  # the rooms tile the box ...
    assert (boxes[:, :2] >= -1e-9).all() and (boxes[:, 2] <= 12 + 1e-9).all() and (boxes[:, 3] <= 8 + 1e-9).all()
    inter_x = np.minimum(boxes[:, None, 2], boxes[None, :, 2]) - np.maximum(boxes[:, None, 0], boxes[None, :, 0])
    inter_y = np.minimum(boxes[:, None, 3], boxes[None, :, 3]) - np.maximum(boxes[:, None, 1], boxes[None, :, 1])
    overlap = np.clip(inter_x, 0, None) * np.clip(inter_y, 0, None)
    assert np.allclose(overlap - np.diag(overlap.diagonal()), 0, atol=1e-9)  # ... without overlaps
    if len(areas) == 2:  # one cut: neither room thinner than the minimum side ...
        assert (np.minimum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]) >= MIN_ROOM_SIDE_M - 1e-9).all()
        if max(areas) / min(areas) < 3:  # ... and similar rooms exactly in proportion
            assert np.allclose(got, 96.0 * np.array(areas) / sum(areas))


def test_layouts_rooms_doors_and_viewpoints() -> None:
    priors = load_priors()
    for h in range(8):
        rng = np.random.default_rng([42, h])
        layout = make_layout(rng, priors)
        vps = place_viewpoints(rng, layout, priors.house)
        levels = len(layout.level_z)
        assert len(layout.stairs) == levels - 1
        for lower, upper in layout.stairs:
            assert layout.room_letter[lower] == layout.room_letter[upper] == "s"
            assert layout.room_level[upper] == layout.room_level[lower] + 1
            assert np.allclose(layout.room_box[lower], layout.room_box[upper])
        # doors join rooms of one level and lie on their shared wall
        for (a, b), seg in zip(layout.door_rooms, layout.door_segment):
            assert layout.room_level[a] == layout.room_level[b]
            for room in (a, b):
                box = layout.room_box[room]
                assert (seg[:, 0] >= box[0] - 1e-9).all() and (seg[:, 0] <= box[2] + 1e-9).all()
                assert (seg[:, 1] >= box[1] - 1e-9).all() and (seg[:, 1] <= box[3] + 1e-9).all()
        # every room holds a viewpoint, and every viewpoint lies in its region's box
        assert set(vps.region.tolist()) == set(range(layout.num_rooms))
        box = layout.room_box[vps.region]
        xy = vps.positions[:, :2]
        assert ((xy >= box[:, :2] - 1e-6) & (xy <= box[:, 2:] + 1e-6)).all()
        inc = vps.included
        adj = vps.unobstructed[np.ix_(inc, inc)]
        assert connected_components(adj, directed=False)[0] == 1
        assert (vps.visible | ~vps.unobstructed).all()
