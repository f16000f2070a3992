"""``vnla validate``: read everything in a data root and report every problem with its location.

Validation is a list of checkers, each ``(root: DataRoot) -> list[Problem]``, run in order by
:func:`validate`. A checker reports problems instead of raising; a :class:`DataError` escaping a
checker is recorded as one problem, so one broken file never hides the others.

Adding a checker from another module (e.g. re-checking multi-priority tasks against their
filters): write ``def check_something(root: DataRoot) -> list[Problem]`` in your module (import
:class:`Problem` from here) and add ``"package.module:check_something"`` to :data:`EXTRA_CHECKERS`
below. Extra checkers are named by string and imported when validation runs, so your module may
import this one without an import cycle.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from vnla_tools.errors import DataError
from vnla_tools.io.atomic import stale_temporaries
from vnla_tools.io.connectivity import NavGraph, parse_connectivity
from vnla_tools.io.dataroot import SPLITS, DataRoot
from vnla_tools.io.house import House, read_house
from vnla_tools.io.panorama_regions import panorama_table_from_house, read_panorama_to_region
from vnla_tools.io.tasks import (
    detect_task_format,
    find_task_files,
    graph_problems,
    parse_task_json,
    schema_problems,
)

PROBLEMS_PER_FILE = 20  # task problems listed per file; the rest are counted in one line


@dataclass(frozen=True)
class Problem:
    """One problem: the file, where in it (line/field/task), and what is wrong."""

    path: str
    location: str
    message: str

    def __str__(self) -> str:
        return ": ".join(part for part in (self.path, self.location, self.message) if part)

    @classmethod
    def from_error(cls, error: DataError, path: str | Path | None = None, root: DataRoot | None = None) -> Problem:
        """The problem a DataError describes (``path`` when the error names no file; paths relative to ``root``)."""
        where = []
        if error.line is not None:
            where.append(f"line {error.line}" + (f", column {error.column}" if error.column is not None else ""))
        if error.field is not None:
            where.append(f"field '{error.field}'")
        file = Path(error.path) if error.path else (Path(path) if path else None)
        shown = "" if file is None else (_rel(root, file) if root is not None else str(file))
        return cls(shown, ", ".join(where), error.message)


Checker = Callable[[DataRoot], list[Problem]]


def _rel(root: DataRoot, path: Path) -> str:
    try:
        return str(path.relative_to(root.path))
    except ValueError:
        return str(path)


def _graphs(root: DataRoot) -> tuple[dict[str, NavGraph], list[Problem]]:
    """Every connectivity file that parses, and a problem for each one that does not."""
    graphs: dict[str, NavGraph] = {}
    problems: list[Problem] = []
    try:
        scans = root.scans()
    except DataError as exc:
        return graphs, [Problem.from_error(exc, root=root)]
    for scan in scans:
        path = root.connectivity_file(scan)
        if not path.exists():
            problems.append(Problem(_rel(root, path), "", f"scan {scan} is listed but has no connectivity file"))
            continue
        try:
            graphs[scan] = parse_connectivity(path, scan)
        except DataError as exc:
            problems.append(Problem.from_error(exc, path, root=root))
    return graphs, problems


def check_connectivity(root: DataRoot) -> list[Problem]:
    """Each listed scan has a connectivity file that parses (docs/reference/formats.md §3)."""
    return _graphs(root)[1]


def check_splits(root: DataRoot) -> list[Problem]:
    """The three split files exist, name known scans, and no scan is in two splits."""
    problems: list[Problem] = []
    known = set(root.scans()) if root.connectivity_dir.is_dir() else set()
    owner: dict[str, str] = {}
    for split in SPLITS:
        path = root.split_file(split)
        if not path.exists():
            problems.append(Problem(_rel(root, path), "", "split file not found"))
            continue
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            scan = line.strip()
            if not scan:
                continue
            if scan not in known:
                problems.append(Problem(_rel(root, path), f"line {number}", f"unknown scan '{scan}'"))
            if scan in owner:
                problems.append(Problem(_rel(root, path), f"line {number}", f"scan {scan} is also in {owner[scan]}"))
            owner.setdefault(scan, split)
    return problems


def _house_problems(root: DataRoot, scan: str, house: House, graph: NavGraph | None) -> list[Problem]:
    if graph is None:
        return []
    path = _rel(root, root.house_file(scan))
    names = set(house.panoramas["name"])
    missing = [vp for vp, inc in zip(graph.ids, graph.included) if inc and vp not in names]
    if missing:
        return [
            Problem(
                path,
                "panoramas",
                f"{len(missing)} included viewpoint(s) of the connectivity graph have no "
                f"panorama line, e.g. {missing[0]}",
            )
        ]
    return []


def check_houses(root: DataRoot) -> list[Problem]:
    """Every ``.house`` parses, its panoramas cover the graph's included viewpoints, and its
    ``panorama_to_region.txt`` (when present) parses and agrees with the house."""
    if not root.connectivity_dir.is_dir():
        return []  # check_connectivity reports the missing folder
    scans = [s for s in root.scans() if root.house_file(s).exists() or root.panorama_to_region_file(s).exists()]
    if not scans:
        return []
    graphs, _ = _graphs(root)
    problems: list[Problem] = []
    for scan in tqdm(scans, desc="houses", unit="house", file=sys.stderr, leave=False, disable=not sys.stderr.isatty()):
        house = None
        if root.house_file(scan).exists():
            try:
                house = read_house(root.house_file(scan))
            except DataError as exc:
                problems.append(Problem.from_error(exc, root=root))
                continue
            problems += _house_problems(root, scan, house, graphs.get(scan))
        mapping_file = root.panorama_to_region_file(scan)
        if not mapping_file.exists():
            continue
        try:
            mapping = read_panorama_to_region(mapping_file)
        except DataError as exc:
            problems.append(Problem.from_error(exc, root=root))
            continue
        graph = graphs.get(scan)
        if graph is not None:
            unknown = [vp for vp in mapping["viewpoint"] if vp not in graph.index]
            if unknown:
                problems.append(
                    Problem(
                        _rel(root, mapping_file),
                        "viewpoint",
                        f"{len(unknown)} viewpoint(s) not in scan {scan}, e.g. {unknown[0]}",
                    )
                )
        if house is not None and not mapping.equals(panorama_table_from_house(house)):
            table = panorama_table_from_house(house)
            derived = dict(zip(table["viewpoint"], table["label"]))
            given = dict(zip(mapping["viewpoint"], mapping["label"]))
            differ = sorted(vp for vp in set(derived) | set(given) if derived.get(vp) != given.get(vp))
            detail = (
                f"e.g. {differ[0]}: file {given.get(differ[0])}, house {derived.get(differ[0])}"
                if differ
                else "panorama or region indices differ"
            )
            problems.append(Problem(_rel(root, mapping_file), "", f"disagrees with the .house file ({detail})"))
    return problems


def _split_of_file(name: str) -> str | None:
    stem = Path(name).stem
    for split in ("val_seen", "val_unseen", "test_seen", "test_unseen", "train"):
        if stem.endswith("_" + split):
            return split
    return None


def _house_split_problems(root: DataRoot, path: Path, items: list[dict]) -> list[Problem]:
    """Seen and train tasks must use training houses; unseen ones the val / test houses."""
    split = _split_of_file(path.name)
    if split is None:
        return []
    expected = {
        "train": "train",
        "val_seen": "train",
        "test_seen": "train",
        "val_unseen": "val",
        "test_unseen": "test",
    }[split]
    if not root.split_file(expected).exists():
        return []
    allowed = set(root.split_scans(expected))
    wrong = sorted({item["scan"] for item in items} - allowed)
    if wrong:
        return [Problem(_rel(root, path), "scan", f"{len(wrong)} scan(s) not in the {expected} split, e.g. {wrong[0]}")]
    return []


def _limited(problems: list[Problem], path: str) -> list[Problem]:
    if len(problems) <= PROBLEMS_PER_FILE:
        return problems
    more = len(problems) - PROBLEMS_PER_FILE
    return problems[:PROBLEMS_PER_FILE] + [Problem(path, "", f"... and {more} more problem(s) in this file")]


def check_task_files(root: DataRoot) -> list[Problem]:
    """Every task file (``asknav/``, ``noroom/``, ``mp/<type>/``): schema, graph and split-house checks."""
    files = find_task_files(root)
    if not files:
        return []
    graphs, _ = _graphs(root)
    problems: list[Problem] = []
    for path in tqdm(
        files, desc="task files", unit="file", file=sys.stderr, leave=False, disable=not sys.stderr.isatty()
    ):
        rel = _rel(root, path)
        try:
            items = parse_task_json(path)
            if not items:
                continue
            kind = detect_task_format(items)
        except DataError as exc:
            problems.append(Problem.from_error(exc, rel, root=root))
            continue
        found = schema_problems(items, kind)
        if not found:
            found = graph_problems(items, graphs, kind)
        listed = [
            Problem(rel, f"task {p.index}" + (f", field '{p.field}'" if p.field else ""), p.message) for p in found
        ]
        problems += _limited(listed, rel)
        if not found:
            problems += _house_split_problems(root, path, items)
    return problems


def check_features(root: DataRoot) -> list[Problem]:
    """When the root has image features: the store opens and serves every included viewpoint of every scan."""
    if not root.features_dir.is_dir():
        return []
    from vnla_tools.io.features import open_feature_store

    try:
        store = open_feature_store(root)
    except DataError as exc:
        return [Problem.from_error(exc, _rel(root, root.features_dir), root=root)]
    except (KeyError, ValueError, TypeError) as exc:  # a store whose manifest lacks or garbles an entry
        return [Problem(_rel(root, root.features_dir), "", f"feature store cannot be opened: {exc!r}")]
    graphs, _ = _graphs(root)
    problems = []
    for scan, graph in graphs.items():
        vp = np.nonzero(graph.included)[0]
        if not len(vp):
            continue
        try:
            store.features([scan] * len(vp), vp, np.zeros(len(vp), dtype=np.int64))
        except DataError as exc:
            problems.append(Problem.from_error(exc, _rel(root, root.features_dir), root=root))
    return problems


def check_temporaries(root: DataRoot) -> list[Problem]:
    """Temporary files of killed writers (``.<name>.<host>-<pid>.<random>.tmp``) anywhere in the root."""
    problems = []
    for folder, _, files in sorted(os.walk(root.path)):
        if not any(name.endswith(".tmp") for name in files):
            continue
        for path in stale_temporaries(folder):
            size = path.stat().st_size if path.exists() else 0
            problems.append(
                Problem(
                    _rel(root, path),
                    "",
                    f"temporary file of a killed writer ({size / 1e6:.1f} MB); "
                    "the next write into this folder removes it",
                )
            )
    return problems


CHECKERS: list[Checker] = [
    check_connectivity,
    check_splits,
    check_houses,
    check_task_files,
    check_features,
    check_temporaries,
]
EXTRA_CHECKERS: list[str] = [
    "vnla_tools.tasks.mp_filters:check_mp_tasks"
]  # "package.module:function" entries, imported when validation runs


def all_checkers() -> list[Checker]:
    """The built-in checkers followed by the extra ones, imported by name."""
    extra = []
    for spec in EXTRA_CHECKERS:
        module, _, name = spec.partition(":")
        extra.append(getattr(importlib.import_module(module), name))
    return CHECKERS + extra


def validate(root: DataRoot, checkers: Iterable[Checker] | None = None) -> list[Problem]:
    """Run every checker on ``root`` and return all problems found (empty = valid)."""
    problems: list[Problem] = []
    for checker in checkers if checkers is not None else all_checkers():
        try:
            problems += checker(root)
        except DataError as exc:
            problems.append(Problem.from_error(exc, root=root))
    return problems
