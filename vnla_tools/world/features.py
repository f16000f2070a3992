"""What each of a viewpoint's 36 views sees: weighted object labels, as sparse rows (the synthetic features' source).

A view (docs/reference/simulator.md §1: viewIndex = heading_step + 12 * level, heading 0 = +y, clockwise, elevation
-30/0/+30 degrees) sees an object when its centre is inside the MatterSim camera frustum (60 degree
vertical field of view, 640x480, so tan(horizontal half-angle) = tan(30) * 4/3), within
``VIEW_RANGE_M``, and not behind a wall: the object is in a room the viewpoint stands in, or in a
room beside it with the sight line passing through the door or opening between the two. Weight =
``exp(-distance / WEIGHT_SCALE_M)``, summed over the instances of a label.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vnla_tools.camera import NUM_VIEWS, VIEW_RANGE_M, in_frustum, view_axes
from vnla_tools.world.layout import Layout
from vnla_tools.world.objects import Objects
from vnla_tools.world.viewpoints import Viewpoints, crosses_opening

WEIGHT_SCALE_M = 3.5


@dataclass
class ViewContents:
    """Sparse view rows of one house: row ``v * 36 + k`` holds ``labels[indptr[r]:indptr[r+1]]``."""

    indptr: np.ndarray  # [n * 36 + 1] int64
    labels: np.ndarray  # [nnz] uint16, accepted-object index
    weights: np.ndarray  # [nnz] float32
    room: np.ndarray  # [n * 36] uint8, region-letter index of the viewpoint's region


def line_of_sight(layout: Layout, viewpoints: Viewpoints, objects: Objects) -> np.ndarray:
    """[n, m] bool: object centre not behind a wall from the viewpoint (own room, or through a door)."""
    direct = viewpoints.direct_rooms
    in_room = (objects.region[None, :] == direct[:, :1]) | (objects.region[None, :] == direct[:, 1:2])
    sight = in_room.copy()
    xy = viewpoints.positions[:, :2]
    for (a, b), seg in zip(layout.door_rooms, layout.door_segment):
        for near, far in ((a, b), (b, a)):
            vps = np.flatnonzero((direct == near).any(axis=1) & ~(direct == far).any(axis=1))
            objs = np.flatnonzero(objects.region == far)
            if len(vps) and len(objs):
                through = crosses_opening(xy[vps][:, None, :], objects.centre[objs][None, :, :2], seg)
                sight[np.ix_(vps, objs)] |= through
    return sight


def view_contents(layout: Layout, viewpoints: Viewpoints, objects: Objects, letter_index: np.ndarray) -> ViewContents:
    """Sparse (label, weight) rows for every (viewpoint, view); ``letter_index[r]`` = letter index of room r."""
    n, m = viewpoints.count, objects.count
    rooms = np.repeat(letter_index[viewpoints.region].astype(np.uint8), NUM_VIEWS)
    if m == 0:
        return ViewContents(
            np.zeros(n * NUM_VIEWS + 1, np.int64), np.zeros(0, np.uint16), np.zeros(0, np.float32), rooms
        )
    forward, right, up = view_axes()
    delta_all = objects.centre[None, :, :] - viewpoints.positions[:, None, :]  # [n, m, 3]
    dist_all = np.linalg.norm(delta_all, axis=2)
    vp, obj = np.nonzero(line_of_sight(layout, viewpoints, objects) & (dist_all <= VIEW_RANGE_M))
    delta = delta_all[vp, obj]  # [P, 3]
    depth, across, high = delta @ forward.T, delta @ right.T, delta @ up.T  # [P, 36]
    seen = in_frustum(depth, across, high)
    pair, view = np.nonzero(seen)
    row = vp[pair] * NUM_VIEWS + view
    num_labels = int(objects.label.max()) + 1
    key = row * num_labels + objects.label[obj[pair]]
    w = np.exp(-dist_all[vp[pair], obj[pair]] / WEIGHT_SCALE_M)
    uniq, inverse = np.unique(key, return_inverse=True)
    summed = np.bincount(inverse, weights=w, minlength=len(uniq))
    urow = uniq // num_labels
    indptr = np.zeros(n * NUM_VIEWS + 1, np.int64)
    np.cumsum(np.bincount(urow, minlength=n * NUM_VIEWS), out=indptr[1:])
    return ViewContents(indptr, (uniq % num_labels).astype(np.uint16), summed.astype(np.float32), rooms)
