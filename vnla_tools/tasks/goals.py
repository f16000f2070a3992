"""Goal viewpoints of object instances and the targets of AskNav / NoRoom tasks in one house.

Goal rule (the toolkit's own, docs/reference/datasets.md §1 leaves it open): an object instance (an O line with a
region and an accepted category) is served by the *included graph viewpoint of its own region
nearest (3-D Euclidean) to the instance centre*; ties go to the lower viewpoint index. Instances
whose region holds no such viewpoint are not served.

Targets:

- **AskNav** ``(label, room letter)`` for every room letter with a VNLA name: the goals are the goal
  viewpoints of every served instance of the label in every region with that letter (so
  ``find a chair in one of the bedrooms`` accepts a chair in any bedroom).
- **NoRoom** ``label``: the goals are the goal viewpoints of every served instance of the label in
  the house, in any region.

Goals are distinct viewpoints in increasing viewpoint-index order; ``object_indices`` lists the
O-line indices of the served instances (ascending); ``end_regions`` the distinct regions of the goals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import NavGraph
from vnla_tools.io.house import House
from vnla_tools.io.labels import accepted_objects, object_index_by_category_mapping, room_name
from vnla_tools.tasks.templates import asknav_instruction, noroom_instruction

KINDS = ("asknav", "noroom")


@dataclass(frozen=True)
class HouseLayout:
    """What task generation needs from one house, aligned with its navigation graph."""

    scan: str
    viewpoint_region: np.ndarray  # [n_viewpoints] region index of each graph viewpoint, -1 when none
    eligible: np.ndarray  # [n_viewpoints] bool: included graph node with a region
    region_letter: list[str]  # label letter of each region index
    region_names: list[str]  # VNLA room name of each region index ('' for non-goal letters)
    object_index: np.ndarray  # [m] O-line index of each served instance
    object_label: list[str]  # [m] accepted label
    object_region: np.ndarray  # [m] region index
    object_goal: np.ndarray  # [m] goal viewpoint index

    def region_name(self, region: int) -> str:
        """VNLA room name of a region ('' for non-goal letters or no region)."""
        return self.region_names[region] if region >= 0 else ""

    def regions_with_letter(self, letter: str) -> int:
        return sum(1 for x in self.region_letter if x == letter)


@dataclass(frozen=True)
class Target:
    """What a task asks for: its instruction, goal viewpoints and the region/object fields."""

    instruction: str
    object_name: str
    object_indices: list[int]
    goals: np.ndarray  # distinct goal viewpoint indices, ascending
    end_regions: list[int]
    end_region_name: str


def house_layout(house: House, graph: NavGraph) -> HouseLayout:
    """Align a house's regions, panoramas and objects with its graph and apply the goal rule."""
    region_of_name = dict(zip(house.panoramas["name"], house.panoramas["region"].astype(int)))
    viewpoint_region = np.array([region_of_name.get(vp, -1) for vp in graph.ids], dtype=np.int64)
    eligible = graph.included & graph.is_node & (viewpoint_region >= 0)
    labels = accepted_objects()
    by_mapping = object_index_by_category_mapping()
    category_label = [
        labels[by_mapping[m]] if m in by_mapping else None for m in house.categories["category_mapping_index"]
    ]
    objects = house.objects
    index, label, region, goal = [], [], [], []
    centres = objects[["cx", "cy", "cz"]].to_numpy(dtype=np.float64)
    for row, (o_index, o_region, o_category) in enumerate(
        zip(objects["index"].astype(int), objects["region"].astype(int), objects["category"].astype(int))
    ):
        if o_region < 0 or o_category < 0 or category_label[o_category] is None:
            continue
        candidates = np.nonzero(eligible & (viewpoint_region == o_region))[0]
        if not len(candidates):
            continue
        gaps = np.linalg.norm(graph.positions[candidates] - centres[row], axis=1)
        index.append(o_index)
        label.append(category_label[o_category])
        region.append(o_region)
        goal.append(int(candidates[np.argmin(gaps)]))
    return HouseLayout(
        scan=graph.scan,
        viewpoint_region=viewpoint_region,
        eligible=eligible,
        region_letter=list(house.regions["label"]),
        region_names=[room_name(x) for x in house.regions["label"]],
        object_index=np.array(index, dtype=np.int64),
        object_label=label,
        object_region=np.array(region, dtype=np.int64),
        object_goal=np.array(goal, dtype=np.int64),
    )


def _target(layout: HouseLayout, members: np.ndarray, instruction: str, label: str, region_name: str) -> Target:
    goals = np.unique(layout.object_goal[members])
    end_regions = sorted({int(r) for r in layout.viewpoint_region[goals]})
    return Target(
        instruction=instruction,
        object_name=label,
        object_indices=sorted(int(i) for i in layout.object_index[members]),
        goals=goals,
        end_regions=end_regions,
        end_region_name=region_name,
    )


def _groups(keys: list) -> dict:
    """Row positions of each distinct key, keys in sorted order."""
    groups: dict = {}
    for row, key in enumerate(keys):
        groups.setdefault(key, []).append(row)
    return {key: np.array(groups[key], dtype=np.intp) for key in sorted(groups)}


def house_targets(layout: HouseLayout, kind: str) -> list[Target]:
    """Every target of ``kind`` in the house, sorted by (label, room letter) for AskNav, label for NoRoom."""
    targets = []
    if kind == "asknav":
        letters = [layout.region_letter[r] for r in layout.object_region.tolist()]
        for (label, letter), members in _groups(list(zip(layout.object_label, letters))).items():
            if not room_name(letter):
                continue
            text = asknav_instruction(label, letter, layout.regions_with_letter(letter))
            targets.append(_target(layout, members, text, label, room_name(letter)))
    elif kind == "noroom":
        for label, members in _groups(layout.object_label).items():
            names = {layout.region_name(int(r)) for r in layout.object_region[members]}
            common = names.pop() if len(names) == 1 else ""
            targets.append(_target(layout, members, noroom_instruction(label), label, common))
    else:
        raise DataError(f"unknown task kind {kind!r} (expected {', '.join(KINDS)})", field="kinds")
    return targets
