"""A generated house in the real formats: connectivity JSON items and a :class:`~vnla_tools.io.house.House`."""

from __future__ import annotations

import json
from typing import cast

import numpy as np
import pandas as pd

from vnla_tools.io.house import Bbox, House
from vnla_tools.io.labels import object_table
from vnla_tools.world.layout import Layout
from vnla_tools.world.objects import Objects
from vnla_tools.world.viewpoints import Viewpoints

BASE62 = "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz"
DOOR_HEIGHT_M = 2.1
DECIMALS = 6


def scan_names(rng: np.random.Generator, count: int) -> list[str]:
    """``count`` distinct 11-character base62 names like Matterport's scan ids, sorted."""
    names: set[str] = set()
    while len(names) < count:
        names.add("".join(BASE62[i] for i in rng.integers(0, 62, size=11)))
    return sorted(names)


def image_ids(rng: np.random.Generator, count: int) -> list[str]:
    """``count`` distinct 32-hex-character viewpoint ids."""
    ids: list[str] = []
    seen: set[str] = set()
    while len(ids) < count:
        text = "".join(f"{b:02x}" for b in rng.integers(0, 256, size=16))
        if text not in seen:
            seen.add(text)
            ids.append(text)
    return ids


def _pose(yaw: float, position: np.ndarray) -> list[float]:
    """Camera-to-world 4x4 (row-major) like Matterport's: camera z forward (horizontal), camera y down."""
    c, s = np.cos(yaw), np.sin(yaw)
    matrix = np.array(
        [[c, 0.0, s, position[0]], [-s, 0.0, c, position[1]], [0.0, -1.0, 0.0, position[2]], [0, 0, 0, 1]]
    )
    return [float(v) + 0.0 for v in np.round(matrix, DECIMALS).reshape(-1)]


def connectivity_json(rng: np.random.Generator, ids: list[str], viewpoints: Viewpoints) -> str:
    """The ``<scan>_connectivity.json`` text (compact, like Matterport's files)."""
    yaws = rng.uniform(0, 2 * np.pi, size=len(ids))
    items = []
    for v, vp in enumerate(ids):
        items.append(
            {
                "image_id": vp,
                "pose": _pose(yaws[v], viewpoints.positions[v]),
                "included": bool(viewpoints.included[v]),
                "visible": viewpoints.visible[v].tolist(),
                "unobstructed": viewpoints.unobstructed[v].tolist(),
                "height": round(float(viewpoints.heights[v]), DECIMALS),
            }
        )
    return json.dumps(items, separators=(",", ":"))


def _box_frame(boxes: np.ndarray, zlo: np.ndarray, zhi: np.ndarray) -> dict[str, np.ndarray]:
    return {
        "px": (boxes[:, 0] + boxes[:, 2]) / 2,
        "py": (boxes[:, 1] + boxes[:, 3]) / 2,
        "pz": zlo,
        "xlo": boxes[:, 0],
        "ylo": boxes[:, 1],
        "zlo": zlo,
        "xhi": boxes[:, 2],
        "yhi": boxes[:, 3],
        "zhi": zhi,
    }


def house_tables(scan: str, layout: Layout, viewpoints: Viewpoints, objects: Objects, ids: list[str]) -> House:
    """The ``.house`` content: levels, regions, portals (doors, openings, stairs), panoramas, categories, objects."""
    r = lambda a: np.round(np.asarray(a, dtype=np.float64), DECIMALS)  # noqa: E731
    floor = layout.level_z[layout.room_level]
    top = floor + layout.level_height
    regions = pd.DataFrame(
        {
            "level": layout.room_level,
            "label": layout.room_letter,
            **{k: r(v) for k, v in _box_frame(layout.room_box, floor, top).items()},
            "height": r(np.full(layout.num_rooms, layout.level_height)),
        }
    )
    level_boxes = np.array(
        [
            [
                layout.room_box[layout.room_level == k, 0].min(),
                layout.room_box[layout.room_level == k, 1].min(),
                layout.room_box[layout.room_level == k, 2].max(),
                layout.room_box[layout.room_level == k, 3].max(),
            ]
            for k in range(len(layout.level_z))
        ]
    )
    levels = pd.DataFrame(
        {
            "num_regions": 0,
            "label": "",
            **{
                k: r(v)
                for k, v in _box_frame(level_boxes, layout.level_z, layout.level_z + layout.level_height).items()
            },
        }
    )
    door_floor = layout.level_z[layout.room_level[layout.door_rooms[:, 0]]]
    seg = layout.door_segment
    stairs_box = layout.room_box[layout.stairs[:, 1]]
    stairs_z = layout.level_z[layout.room_level[layout.stairs[:, 1]]]
    portals = pd.DataFrame(
        {
            "region0": np.concatenate([layout.door_rooms[:, 0], layout.stairs[:, 0]]),
            "region1": np.concatenate([layout.door_rooms[:, 1], layout.stairs[:, 1]]),
            "label": ["opening" if w else "door" for w in layout.door_wide] + ["stairs"] * len(layout.stairs),
            "p0x": r(np.concatenate([seg[:, 0, 0], stairs_box[:, 0]])),
            "p0y": r(np.concatenate([seg[:, 0, 1], stairs_box[:, 1]])),
            "p0z": r(np.concatenate([door_floor, stairs_z])),
            "p1x": r(np.concatenate([seg[:, 1, 0], stairs_box[:, 2]])),
            "p1y": r(np.concatenate([seg[:, 1, 1], stairs_box[:, 3]])),
            "p1z": r(np.concatenate([door_floor + DOOR_HEIGHT_M, stairs_z])),
        }
    )
    pos = r(viewpoints.positions)
    panoramas = pd.DataFrame(
        {"name": ids, "region": viewpoints.region, "px": pos[:, 0], "py": pos[:, 1], "pz": pos[:, 2]}
    )
    table = object_table()
    used = np.unique(objects.label)
    categories = table.iloc[used][["category_mapping_index", "category_mapping_name", "mpcat40_index", "mpcat40_name"]]
    category_of = np.full(len(table), -1, dtype=np.int64)
    category_of[used] = np.arange(len(used))
    centre, radii = r(objects.centre), r(objects.radii)
    m = objects.count
    objects_frame = pd.DataFrame(
        {
            "region": objects.region,
            "category": category_of[objects.label],
            "cx": centre[:, 0],
            "cy": centre[:, 1],
            "cz": centre[:, 2],
            "a0x": np.ones(m),
            "a0y": np.zeros(m),
            "a0z": np.zeros(m),
            "a1x": np.zeros(m),
            "a1y": np.ones(m),
            "a1z": np.zeros(m),
            "rx": radii[:, 0],
            "ry": radii[:, 1],
            "rz": radii[:, 2],
        }
    )
    zlo, zhi = layout.level_z.min(), layout.level_z.max() + layout.level_height
    bbox = (*layout.room_box[:, :2].min(axis=0), zlo, *layout.room_box[:, 2:].max(axis=0), zhi)
    return House(
        name=scan,
        label="",
        bbox=cast(Bbox, tuple(float(v) for v in r(bbox))),
        levels=levels,
        regions=regions,
        portals=portals,
        panoramas=panoramas,
        categories=categories.reset_index(drop=True),
        objects=objects_frame,
    )
