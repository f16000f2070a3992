"""Type-level co-occurrence counts from region-object incidence (docs/reference/com.md §2, §4).

Every region of every house becomes one row of a boolean incidence matrix ``X`` (region x object
type: "type present in this region"). Counting each ordered pair of types once per region,
including ``i = j``, is then the matrix product ``X^T X`` (sparse: a region holds few of the 289
types); room-object counts are a bincount of (room, type) over the non-zeros of ``X``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import sparse

RO_COUNTS = ("regions", "houses")


@dataclass(frozen=True)
class Incidence:
    """Object-type sets of regions, stacked over houses.

    ``objects[k, o]`` is True when region ``k`` holds at least one object of type ``o``;
    ``rooms[k]`` is the region's room index (0..30, COM letter order) and ``houses[k]`` the
    position of its house in the input sequence.
    """

    objects: np.ndarray
    rooms: np.ndarray
    houses: np.ndarray

    @property
    def n_types(self) -> int:
        return int(self.objects.shape[1])


def stack_incidences(parts: Sequence[Incidence], n_types: int) -> Incidence:
    """Concatenate per-house incidences, renumbering ``houses`` by position in ``parts``."""
    if not parts:
        empty = np.zeros(0, dtype=np.int64)
        return Incidence(np.zeros((0, n_types), dtype=bool), empty, empty.copy())
    return Incidence(
        objects=np.concatenate([p.objects for p in parts], axis=0),
        rooms=np.concatenate([p.rooms for p in parts]),
        houses=np.concatenate([np.full(len(p.rooms), h, dtype=np.int64) for h, p in enumerate(parts)]),
    )


def cooccurrence_counts(incidence: Incidence) -> np.ndarray:
    """``C[i, j]`` = number of regions containing both types ``i`` and ``j``; ``C[i, i]`` = regions with ``i``.

    Computed as the sparse product ``X^T X`` (single-threaded, exact int64).
    """
    x = sparse.csr_matrix(incidence.objects, dtype=np.int64)
    return np.asarray((x.T @ x).toarray(), dtype=np.int64)


def room_object_counts(incidence: Incidence, n_rooms: int, per: str = "regions") -> np.ndarray:
    """``RO[r, o]``: regions of room type ``r`` whose type set holds ``o`` (``per="regions"``, docs/reference/com.md §4),
    or houses with a region of type ``r`` holding ``o`` (``per="houses"``, the dissertation's wording).
    """
    if per not in RO_COUNTS:
        raise ValueError(f"unknown room-object count {per!r} (expected one of {', '.join(RO_COUNTS)})")
    n_types = incidence.n_types
    region, types = np.nonzero(incidence.objects)
    rooms = incidence.rooms[region]
    if per == "houses":
        keys = np.unique((incidence.houses[region] * n_rooms + rooms) * n_types + types)
        rooms, types = (keys // n_types) % n_rooms, keys % n_types
    counts = np.bincount(rooms * n_types + types, minlength=n_rooms * n_types)
    return counts.reshape(n_rooms, n_types).astype(np.int64)


def rooms_as_items(counts: np.ndarray, room_object: np.ndarray) -> np.ndarray:
    """The COM-RO count matrix: objects first, then one item per room type (docs/reference/com.md §4).

    Object-object block = ``counts``; object-room and room-object blocks = ``room_object``;
    room-room block zero off the diagonal, diagonal = total object incidences of that room type.
    """
    n = counts.shape[0]
    k = room_object.shape[0]
    out = np.zeros((n + k, n + k), dtype=np.result_type(counts, room_object))
    out[:n, :n] = counts
    out[n:, :n] = room_object
    out[:n, n:] = room_object.T
    out[np.arange(n, n + k), np.arange(n, n + k)] = room_object.sum(axis=1)
    return out
