"""Floor plans: levels of axis-aligned rooms with Matterport region letters, doors, and stairs between levels.

Every level shares one rectangular footprint. Multi-level houses keep a strip along one side with the
stairs room (same place on every level) and a corridor beside it; the rest of each level is cut into
rooms by a squarified split of the level's room areas. Doors join rooms that share a wall: a random
spanning tree that prefers public rooms (hallways, living rooms) as hubs, plus extra doors and wide
open-plan openings between public rooms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from vnla_tools.world.priors import LevelProgram, WorldPriors

MIN_SHARED_WALL_M = 1.0
MIN_ROOM_SIDE_M = 1.3
DOOR_MARGIN_M = 0.1


@dataclass
class Layout:
    """One house's plan. Boxes are ``(xlo, ylo, xhi, yhi)`` in metres; level ``k`` has its floor at ``level_z[k]``."""

    level_z: np.ndarray  # [L]
    level_height: float
    room_letter: list[str]  # [R]
    room_level: np.ndarray  # [R] int
    room_box: np.ndarray  # [R, 4]
    door_rooms: np.ndarray  # [D, 2] int, the two rooms a door joins
    door_segment: np.ndarray  # [D, 2, 2] the opening's two end points (x, y) on the shared wall
    door_wide: np.ndarray  # [D] bool, open-plan opening rather than a door
    stairs: np.ndarray  # [S, 2] int, (stairs room on level k, stairs room on level k + 1)

    @property
    def num_rooms(self) -> int:
        return len(self.room_letter)

    def room_area(self) -> np.ndarray:
        box = self.room_box
        return (box[:, 2] - box[:, 0]) * (box[:, 3] - box[:, 1])


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _draw_program(rng: np.random.Generator, program: LevelProgram, priors: WorldPriors, area: float) -> list[str]:
    """Required letters, then optional letters by weight (each up to its maximum) until ``area`` is reached."""
    letters = list(program.required)
    total = sum(_mean_area(priors, letter) for letter in letters)
    counts = {letter: letters.count(letter) for letter in program.optional_letters}
    while total < area:
        room_cap = np.array(
            [counts[letter] < cap for letter, cap in zip(program.optional_letters, program.optional_max)]
        )
        weights = program.optional_weights * room_cap
        if weights.sum() <= 0:
            break
        letter = program.optional_letters[int(rng.choice(len(weights), p=weights / weights.sum()))]
        counts[letter] += 1
        letters.append(letter)
        total += _mean_area(priors, letter)
    return letters


def _mean_area(priors: WorldPriors, letter: str) -> float:
    lo, hi = priors.room_area[letter]
    return float(np.sqrt(lo * hi))


def _strip_aspect(width: float, depth: float, count: int) -> float:
    """Aspect ratio of the cells when a ``width`` x ``depth`` box is cut into ``count`` strips along its long side."""
    long, short = max(width, depth), max(min(width, depth), 1e-9)
    cell = long / count
    return max(cell / short, short / cell)


def squarify(box: tuple[float, float, float, float], areas: list[float]) -> list[tuple[float, float, float, float]]:
    """Cut ``box`` into rectangles about proportional to ``areas``, keeping the order (neighbours in the list
    stay neighbours): each cut takes the split point and direction whose two parts have the squarest rooms,
    widened where needed so that no part is thinner than ``MIN_ROOM_SIDE_M``."""
    if len(areas) == 1:
        return [box]
    xlo, ylo, xhi, yhi = box
    w, d = xhi - xlo, yhi - ylo
    cum = np.cumsum(areas)
    best: tuple[float, int, int, float] | None = None
    for k in range(1, len(areas)):
        frac = cum[k - 1] / cum[-1]
        for axis in (0, 1):
            first = (frac * w, d) if axis == 0 else (w, frac * d)
            second = ((1 - frac) * w, d) if axis == 0 else (w, (1 - frac) * d)
            score = max(_strip_aspect(first[0], first[1], k), _strip_aspect(second[0], second[1], len(areas) - k))
            if best is None or score < best[0] - 1e-12:
                best = (score, k, axis, frac)
    assert best is not None, "a split needs two or more areas"
    _, k, axis, frac = best
    span = w if axis == 0 else d
    if span >= 2 * MIN_ROOM_SIDE_M:  # no sliver rooms: a part is at least MIN_ROOM_SIDE_M thick
        frac = float(np.clip(frac, MIN_ROOM_SIDE_M / span, 1 - MIN_ROOM_SIDE_M / span))
    if axis == 0:
        xm = xlo + frac * w
        parts = (xlo, ylo, xm, yhi), (xm, ylo, xhi, yhi)
    else:
        ym = ylo + frac * d
        parts = (xlo, ylo, xhi, ym), (xlo, ym, xhi, yhi)
    return squarify(parts[0], areas[:k]) + squarify(parts[1], areas[k:])


def _arrange(
    rng: np.random.Generator, letters: list[str], areas: list[float], hosts: dict[str, str]
) -> tuple[list[str], list[float]]:
    """Order rooms for :func:`squarify`: largest first, each small hosted room (closet, bathroom, ...)
    right after a random room of one of its host letters, so the split puts them side by side."""
    free = [i for i in np.argsort(areas, kind="stable")[::-1] if letters[i] not in hosts]
    hosted = [i for i in range(len(letters)) if letters[i] in hosts]
    order = [[i] for i in free]
    for i in hosted:
        candidates = [k for k, group in enumerate(order) if letters[group[0]] in hosts[letters[i]]]
        if not candidates:
            candidates = list(range(len(order)))
        if candidates:
            order[int(rng.choice(candidates))].append(int(i))
        else:
            order.append([int(i)])
    flat = [i for group in order for i in group]
    return [letters[i] for i in flat], [areas[i] for i in flat]


def _shared_walls(boxes: np.ndarray, levels: np.ndarray) -> list[tuple[int, int, int, float, float, float]]:
    """Pairs of rooms on one level sharing a wall: ``(i, j, axis, coord, lo, hi)``; axis 0 = wall at x = coord."""
    walls = []
    eps = 1e-6
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            if levels[i] != levels[j]:
                continue
            a, b = boxes[i], boxes[j]
            for axis, (lo_k, hi_k, olo, ohi) in ((0, (0, 2, 1, 3)), (1, (1, 3, 0, 2))):
                coord = None
                if abs(a[hi_k] - b[lo_k]) < eps:
                    coord = a[hi_k]
                elif abs(b[hi_k] - a[lo_k]) < eps:
                    coord = a[lo_k]
                if coord is None:
                    continue
                lo, hi = max(a[olo], b[olo]), min(a[ohi], b[ohi])
                if hi - lo >= MIN_SHARED_WALL_M:
                    walls.append((i, j, axis, float(coord), float(lo), float(hi)))
    return walls


def _choose_doors(
    rng: np.random.Generator,
    letters: list[str],
    walls: list[tuple[int, int, int, float, float, float]],
    priors: WorldPriors,
    num_rooms: int,
) -> list[tuple[int, bool]]:
    """Spanning tree of the wall graph (Kruskal, public hubs preferred) plus extra doors; (wall, wide)."""
    house = priors.house
    public, leaf = set(house["public_rooms"]), set(house["leaf_rooms"])
    cost = []
    for i, j, *_ in walls:
        li, lj = letters[i], letters[j]
        c = rng.uniform()
        c += 0.0 if (li in public or lj in public) else 1.5
        c += 3.0 if (li in leaf and lj in leaf) else 0.0
        c -= 0.5 if {li, lj} == {"b", "c"} or {li, lj} == {"b", "a"} else 0.0
        cost.append(c)
    parent = list(range(num_rooms))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    doors: list[tuple[int, bool]] = []
    chosen = set()
    for w in np.argsort(cost, kind="stable"):
        i, j = walls[w][0], walls[w][1]
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[ri] = rj
            chosen.add(int(w))
    extra_p = house["extra_door_probability"]
    for w, (i, j, *_rest) in enumerate(walls):
        both_public = letters[i] in public and letters[j] in public
        if w not in chosen:
            if letters[i] in leaf or letters[j] in leaf:
                continue
            if rng.uniform() >= (extra_p["public"] if both_public else extra_p["private"]):
                continue
        wide = both_public and rng.uniform() < house["open_plan_probability"]
        doors.append((w, bool(wide)))
    doors.sort()
    return doors


def _door_geometry(
    rng: np.random.Generator, wall: tuple[int, int, int, float, float, float], wide: bool, door_width: float
) -> tuple[np.ndarray, bool]:
    _, _, axis, coord, lo, hi = wall
    length = hi - lo
    room = length - 2 * DOOR_MARGIN_M
    width = min(rng.uniform(0.5, 0.9) * length, room) if wide else door_width
    wide = wide and width >= 2 * door_width
    if not wide:
        width = min(door_width, room)
    centre = rng.uniform(
        lo + DOOR_MARGIN_M + width / 2, max(hi - DOOR_MARGIN_M - width / 2, lo + DOOR_MARGIN_M + width / 2)
    )
    a, b = centre - width / 2, centre + width / 2
    if axis == 0:
        return np.array([[coord, a], [coord, b]]), wide
    return np.array([[a, coord], [b, coord]]), wide


def _level_kinds(rng: np.random.Generator, priors: WorldPriors) -> list[str]:
    house = priors.house
    options = sorted(house["levels"], key=int)
    probs = np.array([house["levels"][k] for k in options], dtype=float)
    count = int(options[int(rng.choice(len(options), p=probs / probs.sum()))])
    basement = rng.uniform() < float(house["basement_probability"].get(str(count), 0.0))
    kinds = ["ground"] + ["upper"] * (count - 1)
    if basement:
        kinds = ["basement", "ground"] + ["upper"] * (count - 2)
    return kinds


def _connected(num_rooms: int, pairs: list[tuple[int, int]]) -> bool:
    if num_rooms <= 1:
        return True
    rows = [p[0] for p in pairs]
    cols = [p[1] for p in pairs]
    graph = csr_matrix((np.ones(len(pairs)), (rows, cols)), shape=(num_rooms, num_rooms))
    return connected_components(graph, directed=False)[0] == 1


def make_layout(rng: np.random.Generator, priors: WorldPriors, max_tries: int = 20) -> Layout:
    """Draw one house plan (retrying the rare draw whose rooms cannot all be joined by doors)."""
    for _ in range(max_tries):
        layout = _try_layout(rng, priors)
        if layout is not None:
            return layout
    raise RuntimeError("could not draw a connected floor plan")  # pragma: no cover - priors guarantee progress


def _try_layout(rng: np.random.Generator, priors: WorldPriors) -> Layout | None:
    house = priors.house
    kinds = _level_kinds(rng, priors)
    total_area = float(
        np.clip(house["area_median_m2"] * np.exp(house["area_sigma"] * rng.standard_normal()), *house["area_range_m2"])
    )
    multi = len(kinds) > 1
    strip = multi or rng.uniform() < house["corridor_probability_single_level"]
    programs = []
    for kind in kinds:
        letters = _draw_program(rng, priors.programs[kind], priors, total_area / len(kinds))
        if strip and "h" in letters:
            letters.remove("h")  # the corridor of the strip is this level's hallway
        order = rng.permutation(len(letters))
        letters = [letters[i] for i in order]
        areas = [_log_uniform(rng, *priors.room_area[letter]) for letter in letters]
        programs.append(_arrange(rng, letters, areas, house["host_rooms"]))
    main_area = max(sum(areas) for _, areas in programs)
    aspect = rng.uniform(*house["footprint_aspect"])
    depth = float(np.sqrt(main_area / aspect))
    width = main_area / depth
    if rng.uniform() < 0.5:
        width, depth = depth, width
    strip_width = rng.uniform(*house["stairs_width_m"]) if strip else 0.0
    stairs_length = min(rng.uniform(*house["stairs_length_m"]), depth / 2) if multi else 0.0
    depth = max(depth, 2 * stairs_length + 2.0) if multi else depth
    level_height = rng.uniform(*house["level_height_m"])
    origin = rng.uniform(-20.0, 20.0, size=2)
    letters_all: list[str] = []
    levels_all: list[int] = []
    boxes_all: list[tuple[float, float, float, float]] = []
    stairs_rooms: list[int] = []
    for level, (letters, areas) in enumerate(programs):
        if strip:
            if multi:
                stairs_rooms.append(len(letters_all))
                letters_all.append("s")
                levels_all.append(level)
                boxes_all.append((-strip_width, 0.0, 0.0, stairs_length))
            letters_all.append("h")
            levels_all.append(level)
            boxes_all.append((-strip_width, stairs_length, 0.0, depth))
        for letter, box in zip(letters, squarify((0.0, 0.0, width, depth), areas)):
            letters_all.append(letter)
            levels_all.append(level)
            boxes_all.append(box)
    boxes = np.array(boxes_all) + np.tile(origin, 2)
    room_level = np.array(levels_all, dtype=np.int64)
    walls = _shared_walls(boxes, room_level)
    if not _connected(
        len(letters_all), [(w[0], w[1]) for w in walls] + [(a, b) for a, b in zip(stairs_rooms, stairs_rooms[1:])]
    ):
        return None
    doors = _choose_doors(rng, letters_all, walls, priors, len(letters_all))
    segments, wide_flags, pairs = [], [], []
    for w, wide in doors:
        segment, wide = _door_geometry(rng, walls[w], wide, float(house["door_width_m"]))
        segments.append(segment)
        wide_flags.append(wide)
        pairs.append((walls[w][0], walls[w][1]))
    stairs = np.array(list(zip(stairs_rooms, stairs_rooms[1:])), dtype=np.int64).reshape(-1, 2)
    base_z = rng.uniform(-2.0, 2.0)
    return Layout(
        level_z=base_z + level_height * np.arange(len(kinds)),
        level_height=float(level_height),
        room_letter=letters_all,
        room_level=room_level,
        room_box=boxes,
        door_rooms=np.array(pairs, dtype=np.int64).reshape(-1, 2),
        door_segment=np.array(segments).reshape(-1, 2, 2),
        door_wide=np.array(wide_flags, dtype=bool),
        stairs=stairs,
    )
