"""Object instances of the 289 accepted labels placed in rooms according to the priors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vnla_tools.world.layout import Layout
from vnla_tools.world.priors import WorldPriors

AREA_FOR_ONE_EXTRA_M2 = 15.0


@dataclass
class Objects:
    """Objects of one house: accepted-label index, region, centre and half-extents (axis-aligned boxes)."""

    label: np.ndarray  # [m] int, index into accepted_objects()
    region: np.ndarray  # [m] int
    centre: np.ndarray  # [m, 3]
    radii: np.ndarray  # [m, 3]

    @property
    def count(self) -> int:
        return len(self.label)


def _instances(rng: np.random.Generator, layout: Layout, room: int, labels: np.ndarray, priors: WorldPriors) -> Objects:
    """Boxes of the given labels (one per entry) inside ``room``, at the labels' height classes."""
    box = layout.room_box[room]
    k = len(labels)
    lo, hi = priors.size_range[labels, 0], priors.size_range[labels, 1]
    radii = rng.uniform(lo[:, None], hi[:, None], size=(k, 3))
    radii[:, 2] *= 0.6
    half_w, half_d = (box[2] - box[0]) / 2, (box[3] - box[1]) / 2
    radii[:, 0] = np.minimum(radii[:, 0], 0.9 * half_w)
    radii[:, 1] = np.minimum(radii[:, 1], 0.9 * half_d)
    x = rng.uniform(box[0] + radii[:, 0], box[2] - radii[:, 0])
    y = rng.uniform(box[1] + radii[:, 1], box[3] - radii[:, 1])
    z = layout.level_z[layout.room_level[room]] + rng.uniform(
        priors.height_range[labels, 0], priors.height_range[labels, 1]
    )
    return Objects(labels.astype(np.int64), np.full(k, room, dtype=np.int64), np.column_stack([x, y, z]), radii)


def concat(parts: list[Objects]) -> Objects:
    """Objects of several parts, in order."""
    if not parts:
        return Objects(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)))
    return Objects(
        np.concatenate([p.label for p in parts]),
        np.concatenate([p.region for p in parts]),
        np.concatenate([p.centre for p in parts]),
        np.concatenate([p.radii for p in parts]),
    )


def place_objects(rng: np.random.Generator, layout: Layout, priors: WorldPriors) -> Objects:
    """Draw each room's objects: label present with the prior's chance, 1 + Poisson(extra) instances."""
    areas = layout.room_area()
    parts = []
    for room, letter in enumerate(layout.room_letter):
        col = priors.letter_index(letter)
        present = rng.uniform(size=len(priors.labels)) < priors.presence[:, col]
        labels = np.flatnonzero(present)
        scale = np.clip(areas[room] / AREA_FOR_ONE_EXTRA_M2, 0.5, 2.0)
        counts = 1 + rng.poisson(priors.extra[labels, col] * scale)
        parts.append(_instances(rng, layout, room, np.repeat(labels, counts), priors))
    return concat(parts)


def add_missing_labels(
    rng: np.random.Generator, layouts: list[Layout], objects: list[Objects], priors: WorldPriors
) -> list[Objects]:
    """Give every label that no house holds one instance in the world's room most likely to hold it.

    Labels whose rooms do not occur in the world at all stay absent (a tiny world may lack a spa).
    """
    present = np.zeros(len(priors.labels), dtype=bool)
    for objs in objects:
        present[objs.label] = True
    extra: list[list[tuple[int, int]]] = [[] for _ in layouts]
    for label in np.flatnonzero(~present):
        best, where = 0.0, None
        for h, layout in enumerate(layouts):
            for room, letter in enumerate(layout.room_letter):
                p = priors.presence[label, priors.letter_index(letter)]
                if p > best:
                    best, where = p, (h, room)
        if where is not None:
            extra[where[0]].append((where[1], int(label)))
    result = []
    for h, (layout, objs) in enumerate(zip(layouts, objects)):
        parts = [objs] + [_instances(rng, layout, room, np.array([label]), priors) for room, label in extra[h]]
        result.append(concat(parts))
    return result
