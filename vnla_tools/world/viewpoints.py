"""Viewpoints inside the rooms of a :class:`Layout` and the unobstructed / visible relations between them.

Placement: a jittered grid per room (spacing drawn per house), one viewpoint in every narrow doorway,
and one halfway up every flight of stairs. Edges: within a room (rooms are convex, so every pair is in
line of sight) a Gabriel graph plus a few longer sight lines; across open-plan openings the shortest
sight lines through the opening; doorway viewpoints belong to both rooms' graphs; stairs join the
floors through the halfway viewpoint. ``visible`` holds every line of sight (room, opening or door).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from vnla_tools.world.layout import Layout

WALL_MARGIN_M = 0.35
DOORWAY_CLEARANCE_M = 1.0
EXTRA_EDGE_MAX_M = 3.6
EXTRA_EDGE_PROBABILITY = 0.75
OPENING_EDGE_MAX_M = 4.5


@dataclass
class Viewpoints:
    """Viewpoints of one house. ``rooms[v]`` lists the rooms ``v`` sees directly (two for a doorway)."""

    positions: np.ndarray  # [n, 3] camera positions
    heights: np.ndarray  # [n] camera height above the floor
    region: np.ndarray  # [n] int, region (room) index of each viewpoint
    level: np.ndarray  # [n] int
    direct_rooms: np.ndarray  # [n, 2] int, rooms seen without crossing a wall (-1 = none)
    unobstructed: np.ndarray  # [n, n] bool, symmetric, no self loops
    visible: np.ndarray  # [n, n] bool, symmetric, superset of unobstructed
    included: np.ndarray  # [n] bool

    @property
    def count(self) -> int:
        return len(self.region)


def _grid(rng: np.random.Generator, box: np.ndarray, spacing: float) -> np.ndarray:
    xlo, ylo, xhi, yhi = box
    w, d = xhi - xlo, yhi - ylo
    nx, ny = max(1, int(round(w / spacing))), max(1, int(round(d / spacing)))
    gx = xlo + (np.arange(nx) + 0.5) * w / nx
    gy = ylo + (np.arange(ny) + 0.5) * d / ny
    pts = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    pts = pts + rng.uniform(-0.22, 0.22, size=pts.shape) * spacing
    mx, my = min(WALL_MARGIN_M, w / 2), min(WALL_MARGIN_M, d / 2)
    pts[:, 0] = np.clip(pts[:, 0], xlo + mx, xhi - mx)
    pts[:, 1] = np.clip(pts[:, 1], ylo + my, yhi - my)
    return pts


def gabriel_graph(points: np.ndarray) -> np.ndarray:
    """Gabriel graph of 2-D points as a boolean [k, k] matrix (contains the Euclidean MST, so connected)."""
    k = len(points)
    mid = (points[:, None, :] + points[None, :, :]) / 2
    r2 = ((points[:, None, :] - points[None, :, :]) ** 2).sum(-1) / 4
    d2 = ((mid[:, :, None, :] - points[None, None, :, :]) ** 2).sum(-1)  # [k, k, k]
    idx = np.arange(k)
    d2[idx, :, idx] = np.inf
    d2[:, idx, idx] = np.inf
    keep = (d2 >= r2[:, :, None] - 1e-12).all(axis=2)
    np.fill_diagonal(keep, False)
    return keep


def crosses_opening(p: np.ndarray, q: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """Whether segments p->q ([a, b, 2] broadcast) cross the axis-aligned opening ``segment`` ([2, 2])."""
    axis = 0 if abs(segment[0, 0] - segment[1, 0]) < 1e-9 else 1
    other = 1 - axis
    coord = segment[0, axis]
    lo, hi = sorted((segment[0, other], segment[1, other]))
    dp, dq = p[..., axis] - coord, q[..., axis] - coord
    opposite = dp * dq <= 0
    denom = np.where(np.abs(dp - dq) < 1e-12, 1.0, dp - dq)
    t = dp / denom
    at = p[..., other] + t * (q[..., other] - p[..., other])
    return opposite & (np.abs(dp - dq) > 1e-12) & (at >= lo - 1e-9) & (at <= hi + 1e-9)


def _doorways(layout: Layout, grid_xy: list[np.ndarray]) -> list[int]:
    """Doors that get a viewpoint in the opening: every narrow door, and a wide opening that no
    sight line between the two rooms' grid viewpoints passes through."""
    chosen = []
    for d, ((a, b), seg, wide) in enumerate(zip(layout.door_rooms, layout.door_segment, layout.door_wide)):
        if not wide or not crosses_opening(grid_xy[a][:, None, :], grid_xy[b][None, :, :], seg).any():
            chosen.append(d)
    return chosen


def _place(rng: np.random.Generator, layout: Layout, spacing: float):
    """Viewpoint (x, y), region and directly seen rooms: grids, doorways, then halfway up each flight."""
    grid_xy = [_grid(rng, box, spacing) for box in layout.room_box]
    doorways = _doorways(layout, grid_xy)
    door_xy = {d: layout.door_segment[d].mean(axis=0) for d in doorways}
    xy: list[np.ndarray] = []
    region: list[int] = []
    second: list[int] = []
    for r, pts in enumerate(grid_xy):
        near = [door_xy[d] for d in doorways if r in layout.door_rooms[d]]
        if near and len(pts) > 1:
            dist = np.linalg.norm(pts[:, None, :] - np.array(near)[None], axis=2).min(axis=1)
            keep = dist >= DOORWAY_CLEARANCE_M
            pts = pts[keep] if keep.any() else pts[[int(np.argmax(dist))]]
        xy.extend(pts)
        region.extend([r] * len(pts))
        second.extend([-1] * len(pts))
    for d in doorways:
        a, b = (int(x) for x in layout.door_rooms[d])
        own, other = (a, b) if rng.uniform() < 0.5 else (b, a)
        xy.append(door_xy[d])
        region.append(own)
        second.append(other)
    mids = []
    for lower, _upper in layout.stairs:
        box = layout.room_box[lower]
        mids.append(len(xy))
        xy.append(np.array([(box[0] + box[2]) / 2, box[1] + 0.7 * (box[3] - box[1])]))
        region.append(int(lower))
        second.append(-1)
    direct = np.column_stack([np.array(region, dtype=np.int64), np.array(second, dtype=np.int64)])
    return np.array(xy), direct, np.array(mids, dtype=np.int64)


def _link_rooms(
    rng: np.random.Generator,
    layout: Layout,
    xy: np.ndarray,
    direct: np.ndarray,
    flat: np.ndarray,
    unob: np.ndarray,
    visible: np.ndarray,
) -> None:
    """Within each room: everything visible; Gabriel graph plus some longer sight lines unobstructed."""
    for r in range(layout.num_rooms):
        members = flat[(direct[flat, 0] == r) | (direct[flat, 1] == r)]
        if len(members) < 2:
            continue
        pts = xy[members]
        keep = gabriel_graph(pts)
        dist = np.linalg.norm(pts[:, None] - pts[None], axis=2)
        extra = np.triu(rng.uniform(size=keep.shape) < EXTRA_EDGE_PROBABILITY, 1)
        extra = (extra | extra.T) & (dist <= EXTRA_EDGE_MAX_M)
        np.fill_diagonal(extra, False)
        sub = np.ix_(members, members)
        unob[sub] |= keep | extra
        visible[sub] = True


def _link_doors(
    layout: Layout,
    xy: np.ndarray,
    direct: np.ndarray,
    flat: np.ndarray,
    spacing: float,
    unob: np.ndarray,
    visible: np.ndarray,
) -> None:
    """Across each door or opening: sight lines through it visible; for openings the shortest unobstructed."""
    for (a, b), seg, wide in zip(layout.door_rooms, layout.door_segment, layout.door_wide):
        in_a = flat[(direct[flat] == a).any(axis=1) & ~(direct[flat] == b).any(axis=1)]
        in_b = flat[(direct[flat] == b).any(axis=1) & ~(direct[flat] == a).any(axis=1)]
        if not len(in_a) or not len(in_b):
            continue
        through = crosses_opening(xy[in_a][:, None, :], xy[in_b][None, :, :], seg)
        visible[np.ix_(in_a, in_b)] |= through
        if not wide:
            continue
        dist = np.linalg.norm(xy[in_a][:, None] - xy[in_b][None], axis=2)
        cand = np.argwhere(through & (dist <= OPENING_EDGE_MAX_M))
        if not len(cand):
            cand = np.argwhere(through)
        order = np.argsort(dist[cand[:, 0], cand[:, 1]], kind="stable")
        take = cand[order[: max(1, int(round(np.linalg.norm(seg[1] - seg[0]) / spacing)) + 1)]]
        unob[in_a[take[:, 0]], in_b[take[:, 1]]] = True


def place_viewpoints(rng: np.random.Generator, layout: Layout, house: dict) -> Viewpoints:
    """Place viewpoints in ``layout`` and link them; the graph over included viewpoints is connected."""
    spacing = rng.uniform(*house["viewpoint_spacing_m"])
    xy, direct, mids = _place(rng, layout, spacing)
    n = len(xy)
    region = direct[:, 0].copy()
    level = layout.room_level[region]
    cam_lo, cam_hi = house["camera_height_m"]
    cam = rng.uniform(cam_lo, cam_hi, size=n)
    z = layout.level_z[level] + cam
    z[mids] += layout.level_height / 2
    positions = np.round(np.column_stack([xy, z]), 6)
    flat = np.setdiff1d(np.arange(n), mids)
    unob = np.zeros((n, n), dtype=bool)
    visible = np.zeros((n, n), dtype=bool)
    _link_rooms(rng, layout, xy, direct, flat, unob, visible)
    _link_doors(layout, xy, direct, flat, spacing, unob, visible)
    for mid, (lower, upper) in zip(mids, layout.stairs):
        for room in (lower, upper):
            members = flat[direct[flat, 0] == room]
            other = members[int(np.argmin(np.linalg.norm(positions[members] - positions[mid], axis=1)))]
            unob[mid, other] = visible[mid, other] = True
    unob |= unob.T
    visible |= visible.T | unob
    np.fill_diagonal(unob, False)
    np.fill_diagonal(visible, False)
    included = _exclude_some(rng, unob, float(house["excluded_viewpoint_fraction"]), flat, direct)
    return Viewpoints(positions, cam, region, level, direct, unob, visible, included)


def _components(adjacency: np.ndarray) -> int:
    return int(connected_components(csr_matrix(adjacency), directed=False)[0])


def _exclude_some(
    rng: np.random.Generator, unob: np.ndarray, fraction: float, flat: np.ndarray, direct: np.ndarray
) -> np.ndarray:
    """Mark a few grid viewpoints ``included = false`` where the rest of the graph stays connected."""
    n = len(unob)
    included = np.ones(n, dtype=bool)
    if _components(unob) != 1:
        raise RuntimeError("viewpoint graph is not connected")  # pragma: no cover - construction guarantees it
    target = int(np.floor(fraction * n + rng.uniform()))
    candidates = [int(v) for v in rng.permutation(flat) if direct[v, 1] < 0]
    for v in candidates:
        if target <= 0:
            break
        same_room = (direct[:, 0] == direct[v, 0]) & included
        if same_room.sum() < 2:
            continue
        trial = included.copy()
        trial[v] = False
        sub = unob[np.ix_(trial, trial)]
        if _components(sub) == 1:
            included = trial
            target -= 1
    return included
