"""``vnla gen-mp``: explicit, implicit and NoRoom multi-priority datasets (docs/reference/datasets.md §2-6).

:func:`generate_mp` reads the original task files of a data root, generates every house (in
parallel with ``workers``; the result does not depend on it), shuffles with a seeded generator,
cuts the evaluation splits, renumbers ``instr_id`` 1..N and writes, atomically and together,
``<root>/mp/<type>[_<N>]/{asknav|noroom}_<split>.json``, ``stats.csv`` and ``manifest.json``.
"""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import io
import multiprocessing
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO

from tqdm import tqdm

from vnla_tools import __version__
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import atomic_outputs, dumps_json
from vnla_tools.io.connectivity import NavGraph, parse_connectivity
from vnla_tools.io.dataroot import TASK_SPLITS, DataRoot
from vnla_tools.io.outputs import check_output_dir
from vnla_tools.io.task_writer import TaskEncoder, item_text, write_task_texts
from vnla_tools.io.tasks import (
    check_viewpoints,
    detect_task_format,
    parse_task_json,
    resolve_task_file,
    schema_problems,
)
from vnla_tools.tasks.mp_common import House, HouseOutcome, group_houses, shuffled, window_for
from vnla_tools.tasks.mp_explicit import PAIRINGS, ExplicitParams, explicit_house, explicit_tasks
from vnla_tools.tasks.mp_implicit import ImplicitParams, implicit_house, implicit_tasks
from vnla_tools.tasks.mp_stats import SplitSummary, UnitStats, source_row, stats_csv, stats_rows

MP_TYPES = ("explicit", "implicit", "noroom")
SEEN_MODES = ("pooled", "per-split")
SEEN_POOL = ("train", "test_seen", "val_seen")  # the v3 generator's pooling order
NOROOM_DEFAULT_SPLITS = ("test_seen", "test_unseen")


@dataclass(frozen=True)
class MpOptions:
    """Everything ``vnla gen-mp`` can set; the defaults give the dissertation's datasets."""

    task_type: str = "implicit"
    n_subtasks: int = 2
    seed: int = 0
    cap: int = 3000
    eval_size: int = 5000
    splits: tuple[str, ...] | None = None  # default: all five (NoRoom: test_seen, test_unseen)
    pairing: str = "lexicographic"
    window_counts_final_stop: bool | None = None
    window: tuple[int, int] | None = None
    implicit_seen: str = "pooled"
    dedupe: bool = False
    max_candidates: int | None = None
    workers: int = 1
    compress: bool = False  # gzip the task files (<kind>_<split>.json.gz; same JSON text inside)

    def __post_init__(self) -> None:
        if self.task_type not in MP_TYPES:
            raise DataError(f"unknown type '{self.task_type}' (expected one of {', '.join(MP_TYPES)})", field="type")
        if self.n_subtasks < 2:
            raise DataError("a multi-priority task needs at least 2 subtasks", field="subtasks")
        if self.pairing not in PAIRINGS:
            raise DataError(
                f"unknown pairing '{self.pairing}' (expected one of {', '.join(PAIRINGS)})", field="pairing"
            )
        if self.implicit_seen not in SEEN_MODES:
            raise DataError(f"unknown implicit-seen mode '{self.implicit_seen}'", field="implicit_seen")
        if self.cap < 1 or self.eval_size < 1 or self.workers < 1:
            raise DataError("per-house cap, eval size and workers must be positive", field="cap")
        for split in self.splits or ():
            if split not in TASK_SPLITS:
                raise DataError(f"unknown split '{split}' (expected one of {', '.join(TASK_SPLITS)})", field="splits")

    @property
    def source_kind(self) -> str:
        return "noroom" if self.task_type == "noroom" else "asknav"

    @property
    def folder(self) -> str:
        return self.task_type if self.n_subtasks == 2 else f"{self.task_type}_{self.n_subtasks}"

    @property
    def output_splits(self) -> tuple[str, ...]:
        if self.splits:
            return tuple(s for s in TASK_SPLITS if s in self.splits)
        return NOROOM_DEFAULT_SPLITS if self.task_type == "noroom" else TASK_SPLITS


@dataclass(frozen=True)
class Unit:
    """One generation run: source splits pooled per house, and the slices of the shuffled result."""

    name: str
    sources: tuple[str, ...]
    outputs: tuple[tuple[str, int, int | None], ...]  # (split, start, stop)


@dataclass
class MpResult:
    """What :func:`generate_mp` wrote and measured."""

    out_dir: Path
    files: dict[str, Path]
    counts: dict[str, int]
    stats: list[dict]
    notes: list[str] = field(default_factory=list)


def generation_units(options: MpOptions) -> list[Unit]:
    """Which source files feed which output splits (docs/reference/datasets.md §3, §4 and the ``implicit_seen`` option)."""
    wanted = options.output_splits
    e = options.eval_size

    def cut(split: str) -> tuple[str, int, int | None]:
        return (split, 0, None if split == "train" else e)

    if options.task_type == "implicit" and options.implicit_seen == "pooled":
        units = []
        seen = tuple(s for s in ("val_seen", "test_seen", "train") if s in wanted)
        if seen:
            slices = {"val_seen": (0, e), "test_seen": (e, 2 * e), "train": (2 * e, None)}
            units.append(Unit("seen", SEEN_POOL, tuple((s, *slices[s]) for s in seen)))
        units += [Unit(s, (s,), (cut(s),)) for s in ("val_unseen", "test_unseen") if s in wanted]
        return units
    return [Unit(s, (s,), (cut(s),)) for s in wanted]


def source_path(root: DataRoot, kind: str, split: str) -> Path:
    path = resolve_task_file(root.task_file(kind, split))
    if not path.exists():
        raise DataError(
            f"original {kind} task file for split '{split}' not found; run `vnla gen-tasks --data {root.path}` first",
            path=path,
        )
    return path


def load_source(path: Path, kind: str) -> list[dict]:
    """An original task file; DataError if it is of another format or malformed."""
    items = parse_task_json(path)
    if not items:
        return items
    try:
        found = detect_task_format(items)
    except DataError as exc:
        raise DataError(exc.message, path=path) from None
    if found != "original":
        raise DataError(
            f"is a {found} task file; gen-mp needs an original {kind} file (docs/reference/formats.md §4)", path=path
        )
    problems = schema_problems(items, "original", limit=1)
    if problems:
        raise problems[0].error(path)
    return items


def load_graphs_for(
    root: DataRoot, items: Sequence[dict], source: Path, graphs: dict[str, NavGraph]
) -> dict[str, NavGraph]:
    """Add to ``graphs`` the scans the items use; an unknown scan names the first item that uses it."""
    for position, item in enumerate(items):
        scan = item["scan"]
        if scan in graphs:
            continue
        path = root.connectivity_file(scan)
        if not path.exists():
            raise DataError(
                f"item {position}: unknown scan '{scan}' (no {path.name} in the data root)", path=source, field="scan"
            )
        graphs[scan] = parse_connectivity(path, scan)
    return graphs


def _house_job(args: tuple[House, MpOptions, str]) -> HouseOutcome:
    house, options, scope = args
    if options.task_type == "implicit":
        window = window_for("implicit", options.n_subtasks, options.window_counts_final_stop, options.window)
        implicit = ImplicitParams(cap=options.cap, window=window, n_subtasks=options.n_subtasks, dedupe=options.dedupe)
        return implicit_house(house, implicit, options.seed, scope)
    window = window_for("explicit", options.n_subtasks, options.window_counts_final_stop, options.window)
    params = ExplicitParams(options.n_subtasks, options.cap, window, options.pairing, options.max_candidates)
    return explicit_house(house, params, f"{options.seed}/{scope}/{house.scan}")


def _materialise_job(args: tuple[House, MpOptions, list[tuple]]) -> list[tuple[str, list[int]]]:
    """(task text with a placeholder instr_id, trajectory lengths) of each record of one house."""
    house, options, records = args
    tasks = (implicit_tasks if options.task_type == "implicit" else explicit_tasks)(house, records)
    encoder = TaskEncoder()
    return [(item_text(encoder, task), [len(t) for t in task["trajectories"]]) for task in tasks]


def _run(function: Callable, jobs: list, options: MpOptions, desc: str, progress: bool) -> list:
    """``function`` over ``jobs`` in order, in ``workers`` processes when more than one."""
    bar = tqdm(total=len(jobs), desc=desc, unit="house", file=sys.stderr, disable=not progress, leave=False)
    out = []
    try:
        if options.workers == 1 or len(jobs) < 2:
            for job in jobs:
                out.append(function(job))
                bar.update()
            return out
        context = multiprocessing.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        with ProcessPoolExecutor(max_workers=options.workers, mp_context=context) as pool:
            for result in pool.map(function, jobs, chunksize=1):
                out.append(result)
                bar.update()
        return out
    finally:
        bar.close()


def run_houses(houses: list[House], options: MpOptions, scope: str, progress: bool = False) -> list[HouseOutcome]:
    """Valid candidates of every house, in house order (the result does not depend on ``workers``)."""
    return _run(
        _house_job, [(house, options, scope) for house in houses], options, f"gen-mp {options.folder} {scope}", progress
    )


def cut_unit(
    houses: list[House], outcomes: list[HouseOutcome], unit: Unit, options: MpOptions, progress: bool = False
) -> dict[str, list[tuple[str, list[int], str]]]:
    """Shuffle every valid candidate of a unit, cut the output slices and build only their tasks.

    Returns, per output split in file order, (task text, trajectory lengths, scan) of each task.
    """
    order = shuffled([(h, r) for h, o in enumerate(outcomes) for r in range(len(o.records))], options.seed, unit.name)
    slices = {split: order[start:stop] for split, start, stop in unit.outputs}
    wanted: dict[int, list[int]] = {}
    for chosen in slices.values():
        for h, r in chosen:
            wanted.setdefault(h, []).append(r)
    keys = sorted(wanted)
    jobs = [(houses[h], options, [outcomes[h].records[r] for r in wanted[h]]) for h in keys]
    built = _run(_materialise_job, jobs, options, f"gen-mp {options.folder} {unit.name} tasks", progress)
    task_of = {
        (h, r): (text, lengths, houses[h].scan)
        for h, tasks in zip(keys, built)
        for r, (text, lengths) in zip(wanted[h], tasks)
    }
    del built
    return {split: [task_of.pop(key) for key in chosen] for split, chosen in slices.items()}


def output_name(options: MpOptions, split: str) -> str:
    return f"{options.source_kind}_{split}.json" + (".gz" if options.compress else "")


@contextlib.contextmanager
def _task_handle(path: Path, compress: bool) -> Iterator[IO[str]]:
    """A text handle on ``path``: plain UTF-8, or gzip with no name and time in its header (same bytes every run)."""
    with path.open("wb") as raw:
        if not compress:
            with io.TextIOWrapper(raw, encoding="utf-8") as text:
                yield text
            return
        with gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0, compresslevel=6) as packed:
            with io.TextIOWrapper(packed, encoding="utf-8") as text:
                yield text


def generate_mp(
    root: DataRoot,
    options: MpOptions,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    out: str | Path | None = None,
    sources: DataRoot | None = None,
) -> MpResult:
    """Generate and write one multi-priority dataset folder; see the module docstring.

    ``out`` is the output folder (default ``<root>/mp/<type>[_<N>]``); ``sources`` is the folder laid
    out like a data root whose ``asknav/`` or ``noroom/`` files are read (default ``root``). Every
    file is streamed into a temporary sibling; all are renamed together at the end (a failure
    leaves the previous folder content untouched and no new empty folder).
    """
    out_dir = Path(out) if out is not None else root.mp_dir(options.folder)
    check_output_dir(out_dir, what="gen-mp output folder")
    sources = sources or root
    units = generation_units(options)
    split_names = [output_name(options, split) for unit in units for split, _, _ in unit.outputs]
    names = split_names + ["stats.csv", "manifest.json"]
    counts: dict[str, int] = {}
    notes: list[str] = []
    rows: list[dict] = []
    inputs: dict[str, str] = {}
    graphs: dict[str, NavGraph] = {}
    with atomic_outputs([out_dir / name for name in names]) as temps:
        temp_of = dict(zip(names, temps))
        for unit in units:
            houses: list[House] = []
            for split in unit.sources:
                path = source_path(sources, options.source_kind, split)
                inputs[str(path.relative_to(sources.path))] = hashlib.sha256(path.read_bytes()).hexdigest()
                items = load_source(path, options.source_kind)
                rows.append(source_row(options.source_kind, split, items))
                load_graphs_for(root, items, path, graphs)
                check_viewpoints(items, graphs, path)
                houses = _merge_houses(houses, group_houses(items, graphs, path))
            outcomes = run_houses(houses, options, unit.name, progress)
            for outcome in outcomes:
                if not outcome.records:
                    notes.append(f"{unit.name}: house {outcome.scan} has no valid task; skipped")
                notes.extend(f"{unit.name}: {note}" for note in outcome.notes)
            valid = sum(len(o.records) for o in outcomes)
            per_split = cut_unit(houses, outcomes, unit, options, progress)
            summaries = {}
            for split, built in per_split.items():
                with _task_handle(temp_of[output_name(options, split)], options.compress) as handle:
                    counts[split] = write_task_texts(handle, (text for text, _, _ in built))
                summaries[split] = SplitSummary(
                    len(built), [n for _, lengths, _ in built for n in lengths], {scan for _, _, scan in built}
                )
                if split != "train" and len(built) < options.eval_size:
                    notes.append(f"{split}: only {len(built)} valid tasks for an eval size of {options.eval_size}")
            del per_split
            rows += stats_rows(UnitStats(unit.name, options.folder, houses, outcomes, valid), summaries)
            if log:
                log(
                    f"{unit.name}: {valid} valid tasks from {sum(o.candidates for o in outcomes)} candidates in {len(houses)} houses"
                )
        manifest = {
            "tool": "vnla gen-mp",
            "version": __version__,
            "options": {k: v for k, v in asdict(options).items() if k not in ("workers", "compress")},
            "compressed": options.compress,
            "inputs": inputs,
            "outputs": {output_name(options, split): {"tasks": n} for split, n in counts.items()},
        }
        temp_of["stats.csv"].write_text(stats_csv(rows), encoding="utf-8")
        temp_of["manifest.json"].write_text(dumps_json(manifest), encoding="utf-8")
    for name in split_names:  # the other form of a task file written now would shadow or duplicate it
        twin = out_dir / (name[:-3] if name.endswith(".gz") else name + ".gz")
        twin.unlink(missing_ok=True)
    files = {name: out_dir / name for name in names}
    return MpResult(out_dir, files, counts, rows, notes)


def _merge_houses(houses: list[House], more: list[House]) -> list[House]:
    """Pool houses of several source files: items of the same scan appended in file order."""
    by_scan = {h.scan: h for h in houses}
    out = list(houses)
    for house in more:
        if house.scan in by_scan:
            base = by_scan[house.scan]
            by_scan[house.scan] = House(base.scan, base.graph, base.items + house.items)
            out = [by_scan[h.scan] for h in out]
        else:
            by_scan[house.scan] = house
            out.append(house)
    return out
