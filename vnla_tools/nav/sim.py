"""Batched, rendering-free discrete navigation simulator with MatterSim v0.1 semantics (docs/reference/simulator.md).

The whole state of one episode is (viewpoint, view index, step): heading and elevation are
discretised, so the navigable list depends only on (viewpoint, view index). It is computed ONCE
for all 36 views of every viewpoint when the simulator is built (:class:`NavTables`); a batch step
is then a handful of numpy gathers, with no per-episode Python loop.

Array interface (numpy, length B, replaced by every call that changes the state; never write
into them): ``scan_ix`` (index into ``scans``), ``viewpoint_ix`` (list position in the scan's
connectivity file), ``global_ix`` (row in the stacked tables), ``view_index``, ``heading``,
``elevation``, ``step``, ``nav_count``, and the navigable list padded to ``K`` columns:
``nav_ix`` [B, K] (int32 viewpoint_ix, -1 padded, column 0 = current viewpoint), ``nav_mask``,
``nav_rel_heading``, ``nav_rel_elevation``, ``nav_rel_distance`` [B, K] (float32, 0 padded).
A step only moves each episode to its new view-table row (one gather for the target viewpoint,
one for the view after the turn, one for the list length). The ``nav_*`` arrays are views into
one packed record per episode, gathered on the first access after a step; ``heading`` and
``elevation`` are looked up from ``view_index`` on access.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from vnla_tools.camera import (
    ELEVATION_INCREMENT,
    ELEVATION_THRESHOLD,
    HEADING_COUNT,
    HEADING_INCREMENT,
    IMAGE_HEIGHT,
    IMAGE_WIDTH,
    NUM_VIEWS,
    VFOV,
)
from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import NavGraph

# MatterSim keeps navigable candidates within vfov * W / H / 2 = 40 degrees of the camera heading.
CANDIDATE_COS = math.cos(VFOV * IMAGE_WIDTH / IMAGE_HEIGHT / 2)


def snap_heading_step(headings: np.ndarray) -> np.ndarray:
    """Heading step 0..11 of arbitrary headings: mod 2*pi into [0, 2*pi), round half away from zero."""
    h = np.mod(np.asarray(headings, dtype=np.float64), 2 * math.pi)
    q = h / HEADING_INCREMENT
    whole = np.floor(q)
    steps = whole + (q - whole >= 0.5)
    return steps.astype(np.intp) % HEADING_COUNT


def snap_elevation_level(elevations: np.ndarray) -> np.ndarray:
    """Elevation level: 0 (down, e < -15 deg), 1 (level), 2 (up, e > +15 deg); thresholds exclusive."""
    e = np.asarray(elevations, dtype=np.float64)
    return np.where(e < -ELEVATION_THRESHOLD, 0, np.where(e > ELEVATION_THRESHOLD, 2, 1)).astype(np.intp)


def _view_after_table() -> np.ndarray:
    """[36, 3, 3] view index after a turn/look, indexed by (view, sign dh, sign de); sign -1 wraps to slot 2."""
    table = np.zeros((NUM_VIEWS, 3, 3), dtype=np.intp)
    for vi in range(NUM_VIEWS):
        step, level = vi % HEADING_COUNT, vi // HEADING_COUNT
        for dh in (-1, 0, 1):
            for de in (-1, 0, 1):
                new_level = min(max(level + de, 0), 2)
                table[vi, dh, de] = (step + dh) % HEADING_COUNT + HEADING_COUNT * new_level
    return table


def _scan_view_lists(positions: np.ndarray, adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sorted navigable lists of one scan for all 36 views of every viewpoint.

    Returns (ix [n, 36, 1 + D] local viewpoint_ix with -1 padding, rel [3, n, 36, 1 + D], count [n, 36]),
    D = the scan's maximum degree; column 0 is the viewpoint itself.
    """
    n = len(positions)
    pos = positions.astype(np.float32).astype(np.float64)  # MatterSim keeps positions as float32
    degree = adjacency.sum(axis=1)
    d_max = int(degree.max()) if n else 0
    neighbours = np.full((n, d_max), -1, dtype=np.intp)
    rows, cols = np.nonzero(adjacency)
    slot = np.arange(len(rows)) - np.repeat(np.cumsum(degree) - degree, degree)
    neighbours[rows, slot] = cols
    has = neighbours >= 0
    d = pos[np.where(has, neighbours, 0)] - pos[:, None, :]  # [n, D, 3]
    dx, dy, dz = d[..., 0][:, None], d[..., 1][:, None], d[..., 2][:, None]  # [n, 1, D]
    view = np.arange(NUM_VIEWS)
    h = (view % HEADING_COUNT) * HEADING_INCREMENT
    e = (view // HEADING_COUNT - 1) * ELEVATION_INCREMENT
    cx, cy = np.sin(h)[None, :, None], np.cos(h)[None, :, None]  # [1, 36, 1]
    horiz = np.hypot(dx, dy)
    dot = dx * cx + dy * cy
    with np.errstate(invalid="ignore", divide="ignore"):
        visible = has[:, None, :] & (dot / horiz >= CANDIDATE_COS)  # a purely vertical edge is never visible
    rel_h = np.arctan2(dx * cy - dy * cx, dot)
    rel_e = np.arctan2(dz, horiz) - e[None, :, None]
    rel_d = np.broadcast_to(np.sqrt(dx * dx + dy * dy + dz * dz), rel_h.shape)
    key = np.where(visible, np.sqrt(rel_h * rel_h + rel_e * rel_e), np.inf)
    order = np.argsort(key, axis=2, kind="stable")
    count = visible.sum(axis=2)
    sorted_ok = np.take_along_axis(visible, order, axis=2)
    ix = np.full((n, NUM_VIEWS, 1 + d_max), -1, dtype=np.intp)
    ix[:, :, 0] = np.arange(n)[:, None]
    ix[:, :, 1:] = np.where(
        sorted_ok, np.take_along_axis(np.broadcast_to(neighbours[:, None, :], order.shape), order, axis=2), -1
    )
    rel = np.zeros((3, n, NUM_VIEWS, 1 + d_max))
    for k, values in enumerate((rel_h, rel_e, rel_d)):
        rel[k, :, :, 1:] = np.where(sorted_ok, np.take_along_axis(values, order, axis=2), 0.0)
    return ix, rel, count + 1


def record_dtype(k: int) -> np.dtype:
    """One view's navigable list, padded to ``k``: viewpoint_ix (-1 padded), the three relative
    values (0 padded) and the mask."""
    return np.dtype(
        [
            ("ix", np.int32, (k,)),
            ("rel_heading", np.float32, (k,)),
            ("rel_elevation", np.float32, (k,)),
            ("rel_distance", np.float32, (k,)),
            ("mask", np.bool_, (k,)),
        ],
        align=True,
    )


@dataclass(frozen=True, eq=False)
class NavTables:
    """Per-scan data stacked into global arrays once; shared (read-only) by every simulator copy.

    Global row g = ``scan_offset[s] + viewpoint_ix``. View-table row r = g * 36 + view_index.
    ``pair_base[g] + b`` indexes ``distances_flat`` / ``next_hop_flat`` for the pair (g's viewpoint, b).
    """

    scans: list[str]
    graphs: dict[str, NavGraph]
    scan_offset: np.ndarray  # [S + 1]
    scan_of: np.ndarray  # [N]
    local_ix: np.ndarray  # [N]
    positions: np.ndarray  # [N, 3] float64 graph positions
    positions32: np.ndarray  # [N, 3] float32 simulator positions
    included: np.ndarray  # [N] bool
    K: int
    # One ``record_dtype(K)`` record per view-table row, stored as opaque void records: numpy
    # gathers those many times faster than structured ones, and a gathered batch is viewed back.
    view_record: np.ndarray  # [N * 36] void records
    view_record_dtype: np.dtype  # record_dtype(K)
    view_count: np.ndarray  # [N * 36]
    # Row r * K + k: candidate k's global row * 36 (the start of its views in the table), -1 padded.
    view_target: np.ndarray  # [N * 36 * K] int32
    view_viewpoint: np.ndarray  # [N * 36] int32 viewpoint_ix of each row
    view_after: np.ndarray  # [36, 3, 3]
    view_heading: np.ndarray  # [36]
    view_elevation: np.ndarray  # [36]
    pair_base: np.ndarray  # [N]
    distances_flat: np.ndarray  # [sum n^2] float64
    next_hop_flat: np.ndarray  # [sum n^2] viewpoint_ix

    @classmethod
    def build(cls, graphs: Mapping[str, NavGraph]) -> NavTables:
        """Stack the scans and compute every viewpoint's 36 navigable lists (vectorised per scan)."""
        if not graphs:
            raise DataError("a simulator needs at least one navigation graph", field="graphs")
        scans = list(graphs)
        sizes = np.array([graphs[s].num_viewpoints for s in scans], dtype=np.intp)
        offset = np.concatenate([[0], np.cumsum(sizes)]).astype(np.intp)
        per_scan = [_scan_view_lists(graphs[s].positions, graphs[s].adjacency) for s in scans]
        k = max(ix.shape[2] for ix, _, _ in per_scan)
        total = int(offset[-1])
        view_ix = np.full((total, NUM_VIEWS, k), -1, dtype=np.int32)
        view_rel = np.zeros((3, total, NUM_VIEWS, k), dtype=np.float32)
        view_count = np.zeros((total, NUM_VIEWS), dtype=np.intp)
        for s, (ix, rel, count) in enumerate(per_scan):
            a, b, w = offset[s], offset[s + 1], ix.shape[2]
            view_ix[a:b, :, :w] = ix
            view_rel[:, a:b, :, :w] = rel
            view_count[a:b] = count
        pair_sizes = sizes * sizes
        pair_offset = np.concatenate([[0], np.cumsum(pair_sizes)[:-1]]).astype(np.intp)
        scan_of = np.repeat(np.arange(len(scans), dtype=np.intp), sizes)
        local_ix = np.arange(total, dtype=np.intp) - offset[scan_of]
        positions = np.concatenate([graphs[s].positions for s in scans]).astype(np.float64)
        view = np.arange(NUM_VIEWS)
        rows = total * NUM_VIEWS
        flat_ix = view_ix.reshape(rows, k)
        record = np.zeros(rows, dtype=record_dtype(k))
        record["ix"] = flat_ix
        for part, values in zip(("rel_heading", "rel_elevation", "rel_distance"), view_rel):
            record[part] = values.reshape(rows, k)
        record["mask"] = flat_ix >= 0
        row_scan_offset = np.repeat(offset[scan_of], NUM_VIEWS)[:, None]
        target = np.where(flat_ix >= 0, (row_scan_offset + flat_ix) * NUM_VIEWS, -1).astype(np.int32)
        return cls(
            scans=scans,
            graphs=dict(graphs),
            scan_offset=offset,
            scan_of=scan_of,
            local_ix=local_ix,
            positions=positions,
            positions32=positions.astype(np.float32),
            included=np.concatenate([graphs[s].included for s in scans]),
            K=k,
            view_record=record.view(np.dtype((np.void, record.dtype.itemsize))),
            view_record_dtype=record.dtype,
            view_count=view_count.ravel(),
            view_target=target.ravel(),
            view_viewpoint=np.ascontiguousarray(flat_ix[:, 0]),
            view_after=_view_after_table(),
            view_heading=(view % HEADING_COUNT) * HEADING_INCREMENT,
            view_elevation=(view // HEADING_COUNT - 1) * ELEVATION_INCREMENT,
            pair_base=pair_offset[scan_of] + local_ix * sizes[scan_of],
            distances_flat=np.concatenate([graphs[s].distances.ravel() for s in scans]),
            next_hop_flat=np.concatenate([graphs[s].next_hop.ravel() for s in scans]).astype(np.int32),
        )


class BatchSimulator:
    """A batch of MatterSim-equivalent episodes over one or more scans (see module docstring)."""

    def __init__(self, graphs: Mapping[str, NavGraph] | NavTables) -> None:
        self.tables = graphs if isinstance(graphs, NavTables) else NavTables.build(graphs)
        self.scans = self.tables.scans
        self._scan_index = {s: i for i, s in enumerate(self.scans)}
        empty = np.zeros(0, dtype=np.intp)
        self._set_batch(empty, empty, 0)

    @property
    def K(self) -> int:
        """Padded width of the navigable arrays (max candidates + 1)."""
        return self.tables.K

    @property
    def batch_size(self) -> int:
        return len(self._row)

    @property
    def position(self) -> np.ndarray:
        """[B, 3] float32 location points, as MatterSim stores them."""
        return self.tables.positions32[self.global_ix]

    def scan_index(self, scan: str) -> int:
        """Index of ``scan`` in ``scans``; DataError for a scan the simulator was not built with."""
        try:
            return self._scan_index[scan]
        except KeyError:
            raise DataError(f"unknown scan '{scan}' (not loaded in this simulator)", field="scan") from None

    # --- episodes -------------------------------------------------------------------------

    def new_episodes(
        self,
        scans: Sequence[str],
        viewpoints: Sequence[str],
        headings: Sequence[float] | np.ndarray,
        elevations: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        """Start one episode per entry (MatterSim ``newEpisode``): step 0, pose snapped, list computed."""
        if len(scans) != len(viewpoints):
            raise DataError(f"{len(scans)} scans but {len(viewpoints)} viewpoints", field="viewpoints")
        scan_ix = np.empty(len(scans), dtype=np.intp)
        vp_ix = np.empty(len(scans), dtype=np.intp)
        for b, (scan, vp) in enumerate(zip(scans, viewpoints)):
            try:
                scan_ix[b] = self.scan_index(scan)
                vp_ix[b] = self.tables.graphs[scan].ix(vp)
            except DataError as exc:
                raise DataError(f"episode {b}: {exc.message}", field=exc.field) from None
        self.new_episodes_ix(scan_ix, vp_ix, headings, elevations)

    def new_episodes_ix(
        self,
        scan_ix: np.ndarray,
        viewpoint_ix: np.ndarray,
        headings: Sequence[float] | np.ndarray,
        elevations: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        """:meth:`new_episodes` from scan indices and viewpoint list positions (the hot path)."""
        t = self.tables
        scan_ix = np.asarray(scan_ix, dtype=np.intp).ravel()
        viewpoint_ix = np.asarray(viewpoint_ix, dtype=np.intp).ravel()
        headings = np.asarray(headings, dtype=np.float64).ravel()
        elevations = np.zeros(len(scan_ix)) if elevations is None else np.asarray(elevations, dtype=np.float64).ravel()
        b = len(scan_ix)
        if not (len(viewpoint_ix) == len(headings) == len(elevations) == b):
            raise DataError("scans, viewpoints, headings and elevations must have the same length", field="headings")
        bad = np.flatnonzero((scan_ix < 0) | (scan_ix >= len(self.scans)))
        if len(bad):
            raise DataError(f"episode {_list(bad)}: scan index out of range", field="scan_ix")
        size = t.scan_offset[scan_ix + 1] - t.scan_offset[scan_ix]
        bad = np.flatnonzero((viewpoint_ix < 0) | (viewpoint_ix >= size))
        if len(bad):
            raise DataError(f"episode {_list(bad)}: viewpoint index out of range", field="viewpoint_ix")
        g = t.scan_offset[scan_ix] + viewpoint_ix
        bad = np.flatnonzero(~t.included[g])
        if len(bad):
            names = ", ".join(
                f"{self.scans[scan_ix[i]]}/{t.graphs[self.scans[scan_ix[i]]].ids[viewpoint_ix[i]]}" for i in bad[:5]
            )
            raise DataError(f"episode {_list(bad)}: start viewpoint is not included ({names})", field="viewpoint")
        if not (np.isfinite(headings).all() and np.isfinite(elevations).all()):
            raise DataError("headings and elevations must be finite", field="headings")
        view = snap_heading_step(headings) + HEADING_COUNT * snap_elevation_level(elevations)
        self._set_batch(g, view, 0)

    def _set_batch(self, global_ix: np.ndarray, view_index: np.ndarray, step: int) -> None:
        t = self.tables
        self.scan_ix = t.scan_of[global_ix]
        self.scan_base = t.scan_offset[self.scan_ix]
        self._action_shape = (len(global_ix), 3)
        self._view_record, self._view_count_u, self._view_after = (
            t.view_record,
            t.view_count.view(np.uint64),
            t.view_after,
        )
        self._view_target, self._view_viewpoint = t.view_target, t.view_viewpoint
        self._step = step  # every episode of a batch starts together and counts every call
        self._refresh(global_ix * NUM_VIEWS + view_index, view_index)

    def _refresh(self, row: np.ndarray, view_index: np.ndarray) -> None:
        """Move to the view-table rows ``row`` (= global_ix * 36 + view); records are gathered lazily."""
        self._row = row
        self._target_row = row * self.tables.K
        self.view_index = view_index
        self._count_u = self._view_count_u[row]
        self._record: np.ndarray | None = None

    def _records(self) -> np.ndarray:
        """The navigable records of the current rows, ``record_dtype(K)`` (gathered once per step)."""
        if self._record is None:
            self._record = self._view_record[self._row].view(self.tables.view_record_dtype)
        return self._record

    @property
    def step(self) -> np.ndarray:
        """[B] actions since ``new_episodes`` (the same for the whole batch)."""
        return np.full(len(self._row), self._step, dtype=np.intp)

    @property
    def nav_count(self) -> np.ndarray:
        """[B] length of each navigable list (1 = only the current viewpoint)."""
        return self._count_u.view(np.intp)

    @property
    def global_ix(self) -> np.ndarray:
        """[B] row of each episode's viewpoint in the stacked tables."""
        return self._row // NUM_VIEWS

    @property
    def viewpoint_ix(self) -> np.ndarray:
        """[B] list position of each episode's viewpoint in its scan's connectivity file."""
        return self._view_viewpoint[self._row]

    @property
    def heading(self) -> np.ndarray:
        """[B] camera heading in radians, a multiple of 30 deg in [0, 2*pi)."""
        return self.tables.view_heading[self.view_index]

    @property
    def elevation(self) -> np.ndarray:
        """[B] camera elevation in radians: -pi/6, 0 or +pi/6."""
        return self.tables.view_elevation[self.view_index]

    # The navigable arrays are views into the per-episode records gathered by the last step.

    @property
    def nav_ix(self) -> np.ndarray:
        """[B, K] int32 viewpoint_ix of the navigable list, -1 padded; column 0 = current viewpoint."""
        return self._records()["ix"]

    @property
    def nav_rel_heading(self) -> np.ndarray:
        """[B, K] float32 heading of each candidate relative to the camera, positive to the right."""
        return self._records()["rel_heading"]

    @property
    def nav_rel_elevation(self) -> np.ndarray:
        """[B, K] float32 elevation of each candidate relative to the camera."""
        return self._records()["rel_elevation"]

    @property
    def nav_rel_distance(self) -> np.ndarray:
        """[B, K] float32 3-D distance to each candidate."""
        return self._records()["rel_distance"]

    @property
    def nav_mask(self) -> np.ndarray:
        """[B, K] bool, True for the ``nav_count`` real entries."""
        return self._records()["mask"]

    # --- stepping -------------------------------------------------------------------------

    def make_actions(self, actions: np.ndarray) -> None:
        """MatterSim ``makeAction`` for the whole batch: ``actions`` [B, 3] = (index, dh, de).

        Only the sign of the deltas matters; an index outside the navigable list is a DataError
        naming the episode(s), and then no episode moves.
        """
        a = (
            actions
            if type(actions) is np.ndarray and actions.dtype == np.int64
            else np.asarray(actions, dtype=np.int64)
        )
        if a.shape != self._action_shape:
            raise DataError(f"actions must have shape {self._action_shape}, got {a.shape}", field="actions")
        index = a[:, 0]
        # One unsigned comparison rejects both negative and too-large indices.
        if np.count_nonzero(index.view(np.uint64) >= self._count_u):
            self._raise_bad_index(index)
        target = self._view_target[self._target_row + index]  # the target viewpoint's first table row
        sign = np.sign(a)
        view = self._view_after[self.view_index, sign[:, 1], sign[:, 2]]
        self._step += 1
        self._refresh(target + view, view)

    def _raise_bad_index(self, index: np.ndarray) -> None:
        bad = np.flatnonzero((index < 0) | (index >= self.nav_count))
        parts = [
            f"episode {b}: navigable index {int(index[b])} not in 0..{int(self.nav_count[b]) - 1}" for b in bad[:5]
        ]
        more = f" (and {len(bad) - 5} more)" if len(bad) > 5 else ""
        raise DataError("invalid action: " + "; ".join(parts) + more, field="actions")

    # --- views of the state ---------------------------------------------------------------

    def states(self) -> list[dict]:
        """Per-episode MatterSim-style states built from the arrays (slow path, for inspection/IO)."""
        graphs = self.tables.graphs
        nav = zip(
            self.nav_ix.tolist(),
            self.nav_rel_heading.tolist(),
            self.nav_rel_elevation.tolist(),
            self.nav_rel_distance.tolist(),
        )
        pose = zip(
            self.scan_ix.tolist(),
            self.viewpoint_ix.tolist(),
            self.view_index.tolist(),
            self.heading.tolist(),
            self.elevation.tolist(),
            self.step.tolist(),
            self.nav_count.tolist(),
        )
        out = []
        for (scan_ix, vp, view, heading, elevation, step, n), (ix, rel_h, rel_e, rel_d) in zip(pose, nav):
            scan = self.scans[scan_ix]
            ids = graphs[scan].ids
            out.append(
                {
                    "scan": scan,
                    "viewpoint": ids[vp],
                    "view_index": view,
                    "heading": heading,
                    "elevation": elevation,
                    "step": step,
                    "navigable": [(ids[j], h, e, d) for j, h, e, d in zip(ix[:n], rel_h[:n], rel_e[:n], rel_d[:n])],
                }
            )
        return out

    def viewpoint_ids(self) -> list[str]:
        """Current viewpoint id of every episode."""
        t = self.tables
        return [t.graphs[self.scans[s]].ids[v] for s, v in zip(self.scan_ix.tolist(), self.viewpoint_ix.tolist())]

    def copy(self) -> BatchSimulator:
        """Independent copy of the episode state; the (read-only) tables are shared."""
        return self.select(np.arange(len(self._row)))

    def select(self, rows: np.ndarray) -> BatchSimulator:
        """New simulator holding the episodes ``rows`` (indices or a boolean mask), state copied."""
        rows = np.asarray(rows)
        rows = np.flatnonzero(rows) if rows.dtype == bool else rows.astype(np.intp)
        other = object.__new__(BatchSimulator)
        other.tables, other.scans, other._scan_index = self.tables, self.scans, self._scan_index
        other._set_batch(self.global_ix[rows], self.view_index[rows], self._step)
        return other


def _list(indices: np.ndarray) -> str:
    shown = ", ".join(str(int(i)) for i in indices[:5])
    return shown + (f" (and {len(indices) - 5} more)" if len(indices) > 5 else "")
