"""``vnla info``: a summary of what a data root holds, as tables."""

from __future__ import annotations

import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
from tqdm import tqdm

from vnla_tools.io.connectivity import load_graphs
from vnla_tools.io.dataroot import SPLITS, DataRoot
from vnla_tools.io.house import read_house
from vnla_tools.io.labels import object_index_by_category_mapping, region_letters, room_name
from vnla_tools.io.tasks import detect_task_format, find_task_files, parse_task_json


@dataclass
class DataSummary:
    """The tables ``vnla info`` prints."""

    root: Path
    scans: pd.DataFrame  # per split: scans listed, with graphs, viewpoints, included, nodes, edges
    houses: pd.DataFrame  # one row: house files, regions, objects, objects of accepted categories
    rooms: pd.DataFrame  # regions by room label letter (letters present only)
    tasks: pd.DataFrame  # task files: path, format, items, scans
    other: pd.DataFrame  # features and COM files found


def summarise(root: DataRoot, progress: bool = False) -> DataSummary:
    """Read a data root and count what it holds (graphs, splits, houses, tasks, features)."""
    all_scans = root.scans()
    graphs = load_graphs(root, all_scans)
    split_members = {"all": all_scans}
    for split in SPLITS:
        if root.split_file(split).exists():
            split_members[split] = root.split_scans(split)
    rows = []
    for split, members in split_members.items():
        present = [graphs[s] for s in members if s in graphs]
        rows.append(
            {
                "split": split,
                "scans": len(members),
                "with graph": len(present),
                "viewpoints": sum(g.num_viewpoints for g in present),
                "included": sum(int(g.included.sum()) for g in present),
                "graph nodes": sum(int(g.is_node.sum()) for g in present),
                "edges": sum(len(g.edges) for g in present),
            }
        )
    scans = pd.DataFrame(rows)

    accepted = object_index_by_category_mapping()
    letters: Counter[str] = Counter()
    n_houses = n_regions = n_objects = n_accepted = 0
    with_house = [s for s in all_scans if root.house_file(s).exists()]
    for scan in tqdm(with_house, desc="houses", unit="house", file=sys.stderr, disable=not progress, leave=False):
        house = read_house(root.house_file(scan))
        n_houses += 1
        n_regions += len(house.regions)
        letters.update(house.regions["label"])
        objects = house.objects
        n_objects += len(objects)
        category = objects["category"].to_numpy()
        cm = house.categories["category_mapping_index"].to_numpy()
        n_accepted += sum(1 for c in category if c >= 0 and int(cm[c]) in accepted)
    houses = pd.DataFrame(
        [
            {
                "house files": n_houses,
                "regions": n_regions,
                "objects": n_objects,
                "objects of accepted labels": n_accepted,
            }
        ]
    )
    rooms = pd.DataFrame(
        [
            {"letter": c, "room": room_name(c) or "(not a goal room)", "regions": letters[c]}
            for c in region_letters()
            if letters[c]
        ],
        columns=["letter", "room", "regions"],
    )

    task_rows = []
    for path in tqdm(
        find_task_files(root), desc="task files", unit="file", file=sys.stderr, disable=not progress, leave=False
    ):
        items = parse_task_json(path)
        kind = detect_task_format(items) if items else "empty"
        task_rows.append(
            {
                "file": str(path.relative_to(root.path)),
                "format": kind,
                "items": len(items),
                "scans": len({i.get("scan") for i in items if isinstance(i, dict)}),
            }
        )
    tasks = pd.DataFrame(task_rows, columns=["file", "format", "items", "scans"])

    other_rows = []
    for folder in (root.features_dir, root.com_dir):
        if folder.is_dir():
            for path in sorted(p for p in folder.rglob("*") if p.is_file()):
                other_rows.append({"file": str(path.relative_to(root.path)), "bytes": path.stat().st_size})
    other = pd.DataFrame(other_rows, columns=["file", "bytes"])
    return DataSummary(root.path, scans, houses, rooms, tasks, other)


def format_summary(summary: DataSummary, max_files: int = 20) -> str:
    """The summary as plain-text tables."""

    def table(title: str, frame: pd.DataFrame, empty: str) -> str:
        body = frame.to_string(index=False) if len(frame) else f"  ({empty})"
        return f"{title}\n{body}\n"

    other = summary.other
    extra = ""
    if len(other) > max_files:
        extra = f"  ... and {len(other) - max_files} more files ({int(other['bytes'].sum())} bytes in all)\n"
        other = other.head(max_files)
    parts = [
        f"data root: {summary.root}\n",
        table("scans", summary.scans, "none"),
        table("houses", summary.houses, "none"),
        table("regions by room label", summary.rooms, "no .house files"),
        table("task files", summary.tasks, "none found"),
        table("features and COM files", other, "none found") + extra,
    ]
    return "\n".join(parts)
