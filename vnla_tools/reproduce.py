"""``vnla reproduce TABLE``: the whole chain for one of the dissertation's tables or figures.

The experiments are data (``data_specs/experiments.json``, documented in ``docs/experiments.md``):
for each table, its layout, the configs of its rows (``config`` for the full-size run,
``quick_config`` for the CPU preset), the COM matrices and multi-priority datasets it needs, and
the dissertation's own numbers. :func:`reproduce_stages` turns one entry into stages:

data (make-world unless a data root is given, gen-tasks, build-com, gen-mp; each only where its
output is missing) -> train every row's agent -> evaluate it on test seen / unseen with the
evaluation seeds -> ``vnla report`` into ``<out>/reports`` -> ``<out>/table_<id>.md`` and ``.csv``,
each cell ``toolkit / dissertation`` (the toolkit's mean ± 1.95·SEM over seeds, VNLA's convention).

``quick`` uses the CPU presets on a small world so the chain finishes in minutes; without it the
full-size configs run as shipped (100,000 iterations, 5 seeds), meant for a GPU (``device``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import data_specs
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import write_bytes, write_text
from vnla_tools.io.dataroot import TASK_SPLITS, DataRoot
from vnla_tools.io.outputs import check_output_dir
from vnla_tools.report.tables import MP_ROWS, ORIGINAL_COLUMNS, format_value, split_title

if TYPE_CHECKING:
    from vnla_tools.agent.config import AgentConfig

EXPERIMENTS_FILE = Path(data_specs.__file__).parent / "experiments.json"
EVAL_SPLITS = ("test_seen", "test_unseen")
LAYOUTS = ("original", "mp", "stats", "com_figure", "help_figure")


@dataclass(frozen=True)
class Row:
    """One model of a table: its label, configs and the dissertation's numbers per split."""

    label: str
    config: str | None
    quick_config: str | None
    dissertation: dict[str, list[float]] = field(default_factory=dict)
    eval_tasks: str | None = None  # task file pattern relative to the data root ({split}), else the config's

    def config_name(self, quick: bool) -> str | None:
        return self.quick_config if quick else self.config


@dataclass(frozen=True)
class Experiment:
    """One dissertation table or figure (an entry of ``experiments.json``)."""

    id: str
    title: str
    layout: str
    rows: tuple[Row, ...] = ()
    columns: tuple[str, ...] = ()
    task_kind: str = "asknav"
    task_type: str | None = None
    com: tuple[tuple[str, str], ...] = ()
    mp: tuple[str, ...] = ()
    unavailable: str | None = None
    stats_table: str | None = None
    stats_numbers: tuple[tuple[str, str, int, float], ...] = ()

    def task_kinds(self) -> set[str]:
        """Original task kinds the chain needs from gen-tasks."""
        kinds = {"asknav"}
        if self.task_kind == "noroom" or "noroom" in self.mp:
            kinds.add("noroom")
        return kinds


def experiments(path: Path = EXPERIMENTS_FILE) -> dict[str, Experiment]:
    """Every experiment of ``experiments.json`` by id (``3.4.2``, ``4.4.1``, ``fig4.4.2``, ...)."""
    try:
        tables = json.loads(path.read_text(encoding="utf-8"))["tables"]
    except (OSError, json.JSONDecodeError, KeyError) as exc:
        raise DataError(f"unreadable experiments file ({exc})", path=path) from None
    out = {}
    for key, entry in tables.items():
        if entry.get("layout") not in LAYOUTS:
            raise DataError(f"unknown layout '{entry.get('layout')}'", path=path, field=f"{key}.layout")
        rows = tuple(
            Row(r["label"], r.get("config"), r.get("quick_config"), r.get("dissertation", {}), r.get("eval_tasks"))
            for r in entry.get("rows", [])
        )
        out[key] = Experiment(
            id=key,
            title=entry["title"],
            layout=entry["layout"],
            rows=rows,
            columns=tuple(entry.get("columns", ())),
            task_kind=entry.get("task_kind", "asknav"),
            task_type=entry.get("task_type"),
            com=tuple((v, n) for v, n in entry.get("com", ())),
            mp=tuple(entry.get("mp", ())),
            unavailable=entry.get("unavailable"),
            stats_table=entry.get("table"),
            stats_numbers=tuple((d, s, int(n), float(m)) for d, s, n, m in entry.get("dissertation", []))
            if entry["layout"] == "stats"
            else (),
        )
    return out


def experiment(table: str) -> Experiment:
    """The experiment ``table`` (a :class:`DataError` naming the known ids otherwise)."""
    known = experiments()
    if table not in known:
        raise DataError(f"unknown table '{table}' (known: {', '.join(known)})", field="table")
    return known[table]


@dataclass(frozen=True)
class Preset:
    """Sizes of every stage; None = as shipped (full size)."""

    houses: int
    task_scale: float
    mp_eval_size: int
    mp_cap: int
    feature_dim: int
    eval_seeds: int
    train_iters: int | None = None
    mp_train_iters: int | None = None
    batch_size: int | None = None
    val_max_tasks: int | None = None


QUICK = Preset(
    houses=10,
    task_scale=0.04,
    mp_eval_size=40,
    mp_cap=200,
    feature_dim=256,
    eval_seeds=2,
    train_iters=20,
    mp_train_iters=10,
    batch_size=16,
    val_max_tasks=30,
)
FULL = Preset(houses=90, task_scale=1.0, mp_eval_size=5000, mp_cap=3000, feature_dim=2048, eval_seeds=5)


@dataclass
class ReproduceResult:
    """What a reproduction wrote and how long each stage took (seconds)."""

    out: Path
    table_file: Path
    stage_seconds: dict[str, float]
    files: list[Path] = field(default_factory=list)


def _units() -> dict[str, str]:
    units = {key: unit for cols in ORIGINAL_COLUMNS.values() for key, _, unit in cols}
    units.update({key: unit for rows in MP_ROWS.values() for key, _, unit in rows})
    return units


def _names() -> dict[str, str]:
    names = {key: name for cols in ORIGINAL_COLUMNS.values() for key, name, _ in cols}
    names.update({key: name for rows in MP_ROWS.values() for key, name, _ in rows})
    return names


class _Chain:
    """State shared by the stages of one reproduction."""

    def __init__(self, exp: Experiment, out: Path, quick: bool, device: str, data: Path | None, seed: int) -> None:
        self.exp, self.out, self.quick, self.device, self.seed = exp, out, quick, device, seed
        self.size = QUICK if quick else FULL
        self.own_world = data is None
        self.root = DataRoot(out / "data" if data is None else Path(data))
        self.runs = out / "runs"
        self.results: dict[tuple[str, str], dict[str, Any]] = {}  # (row label, split) -> metrics.json
        self.files: list[Path] = []

    # --- data ---------------------------------------------------------------------------------

    def data_stages(self) -> list[tuple[str, Callable[[], Any]]]:
        from vnla_tools.com import build_com_files, default_prefix
        from vnla_tools.com.outputs import ComPaths
        from vnla_tools.tasks.multipriority import MpOptions, generate_mp
        from vnla_tools.tasks.original import generate_original_tasks, parse_sizes
        from vnla_tools.world.make import make_world

        size, root = self.size, self.root
        stages: list[tuple[str, Callable[[], Any]]] = []
        if self.own_world and not (root.path / "connectivity").is_dir():
            stages.append(
                (
                    f"make-world ({size.houses} houses, {size.feature_dim}-d features)",
                    lambda: make_world(root.path, houses=size.houses, seed=self.seed, feature_dim=size.feature_dim),
                )
            )
        needs_tasks = self.exp.layout != "com_figure"
        kinds = (
            sorted(
                k
                for k in self.exp.task_kinds()
                if not all((root.path / k / f"{k}_{s}.json").is_file() for s in TASK_SPLITS)
            )
            if needs_tasks
            else []
        )
        if kinds:
            stages.append(
                (
                    f"gen-tasks ({', '.join(kinds)}; scale {size.task_scale})",
                    lambda: generate_original_tasks(
                        root,
                        seed=self.seed,
                        kinds=kinds,
                        progress=False,
                        workers=1,
                        tasks_per_house=parse_sizes(None, size.task_scale),
                    ),
                )
            )
        for variant, norm in self.exp.com:
            if not ComPaths(default_prefix(root, variant, norm)).pt.is_file():
                stages.append(
                    (f"build-com {variant} {norm}", partial(build_com_files, root, variant=variant, norm=norm))
                )
        for mp_type in self.exp.mp:
            if not (root.mp_dir(mp_type) / "manifest.json").is_file():
                options = MpOptions(task_type=mp_type, seed=self.seed, cap=size.mp_cap, eval_size=size.mp_eval_size)
                stages.append((f"gen-mp {mp_type}", partial(generate_mp, root, options, progress=False)))
        return stages

    # --- agents ---------------------------------------------------------------------------------

    def config(self, name: str) -> AgentConfig:
        from vnla_tools.agent.config import load_config

        size = self.size
        base = load_config(name)
        iters = size.mp_train_iters if base.mp.tasks else size.train_iters
        if iters is None:
            return base
        every = max(1, iters // 2)
        return load_config(
            name,
            {
                "n_iters": iters,
                "batch_size": size.batch_size,
                "log_every": every,
                "save_every": every,
                "val_max_tasks": size.val_max_tasks,
            },
        )

    def train(self, config: AgentConfig, run_dir: Path) -> Any:
        """Train ``config`` into ``run_dir``, continuing a run already there (up to its ``n_iters``)."""
        from vnla_tools.agent.trainer import train

        resume = (run_dir / "checkpoints" / "last.pt").is_file()
        return train(
            config,
            self.root,
            run_dir,
            device=self.device,
            progress=False,
            resume=resume,
            n_iters=config.training.n_iters,
        )

    def agent_stages(self) -> list[tuple[str, Callable[[], Any]]]:
        from vnla_tools.agent.evaluator import DEFAULT_SEEDS, evaluate

        stages: list[tuple[str, Callable[[], Any]]] = []
        trained: set[str] = set()
        seeds = DEFAULT_SEEDS[: self.size.eval_seeds]
        for row in self.exp.rows:
            name = row.config_name(self.quick)
            if name is None:
                raise DataError(f"table {self.exp.id}, row '{row.label}' has no config", field="table")
            config = self.config(name)
            run_dir = self.runs / name
            if name not in trained:
                trained.add(name)
                stages.append(
                    (
                        f"train {row.label} ({name}, {config.training.n_iters} iterations, batch {config.training.batch_size})",
                        partial(self.train, config, run_dir),
                    )
                )
            for split in EVAL_SPLITS:
                tasks = self.root.path / row.eval_tasks.format(split=split) if row.eval_tasks else None
                tag = f"{Path(row.eval_tasks).parent.name}_{split}" if row.eval_tasks else split
                out_dir = run_dir / "eval" / f"{self.exp.id}_{tag}"

                def work(c=config, r=run_dir, s=split, t=tasks, o=out_dir, label=row.label) -> None:
                    metrics, _ = evaluate(
                        self.root,
                        c,
                        split=s,
                        seeds=seeds,
                        run_dir=r,
                        tasks_file=t,
                        out_dir=o,
                        device=self.device,
                        progress=False,
                    )
                    self.results[label, s] = metrics

                stages.append((f"evaluate {row.label} on {tag} ({len(seeds)} seeds)", work))
        return stages

    # --- report and comparison ------------------------------------------------------------------

    def report(self) -> None:
        from vnla_tools.report.build import build_report

        stats = self.root.path if self.exp.layout == "stats" else None
        runs = [self.runs] if self.exp.rows else None
        result = build_report(
            runs, self.out / "reports", data=self.root.path, cells="sem", dataset_stats=stats, maps_per_outcome=1
        )
        self.files.append(result.index)

    def compare(self) -> Path:
        layout = self.exp.layout
        if layout == "original":
            header, rows, records = self._original()
        elif layout == "mp":
            header, rows, records = self._mp()
        elif layout == "stats":
            header, rows, records = self._stats()
        else:
            header, rows, records = self._figure()
        preset = (
            "quick CPU preset (small world, short training: not comparable in value)" if self.quick else "full size"
        )
        seeds = self.size.eval_seeds
        lines = [
            f"# Table {self.exp.id}: {self.exp.title}"
            if not self.exp.id.startswith("fig")
            else f"# Figure {self.exp.id[3:]}: {self.exp.title}",
            "",
            f"Reproduced by `vnla reproduce {self.exp.id}{' --quick' if self.quick else ''}` ({preset}). "
            + (
                "Cells: toolkit / dissertation; the toolkit's value is the mean ± 1.95·SEM over "
                f"{seeds} evaluation seeds, rates in %, lengths in metres."
                if layout in ("original", "mp")
                else "Cells: toolkit / dissertation."
                if layout == "stats"
                else ""
            ),
            "The full report is `reports/index.md`." if layout != "com_figure" else "",
            "",
        ]
        if header:
            lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            lines += ["| " + " | ".join(r) + " |" for r in rows]
        path = self.out / f"table_{self.exp.id}.md"
        write_text(path, "\n".join(lines) + "\n")
        if records:
            buffer = io.StringIO()
            writer = csv.DictWriter(buffer, fieldnames=list(records[0]), lineterminator="\n")
            writer.writeheader()
            writer.writerows(records)
            write_text(path.with_suffix(".csv"), buffer.getvalue())
            self.files.append(path.with_suffix(".csv"))
        self.files.append(path)
        return path

    def _pair(self, metrics: dict[str, Any] | None, key: str, theirs: float | None) -> tuple[str, dict[str, Any]]:
        unit = _units().get(key, "")
        mean = sem = None
        if metrics is not None:
            mean = metrics.get("mean", {}).get(key)
            sem = metrics.get("sem195", {}).get(key)
        ours = format_value(mean, sem, unit)
        shown = "–" if theirs is None else f"{theirs:.2f}"
        scale = 100.0 if unit == "%" else 1.0
        record = {
            "metric": key,
            "toolkit": None if mean is None or not math.isfinite(mean) else mean * scale,
            "toolkit_sem195": None if sem is None or not math.isfinite(sem) else sem * scale,
            "dissertation": theirs,
        }
        return f"{ours} / {shown}", record

    def _original(self) -> tuple[list[str], list[list[str]], list[dict[str, Any]]]:
        names, units = _names(), _units()
        header = ["Model"] + [f"{names[k]} ({units[k]})" if units[k] else names[k] for k in self.exp.columns]
        rows, records = [], []
        for split in EVAL_SPLITS:
            rows.append([f"**{split_title(split)}**"] + [""] * len(self.exp.columns))
            for row in self.exp.rows:
                theirs = row.dissertation.get(split, [None] * len(self.exp.columns))
                cells = [row.label]
                for key, value in zip(self.exp.columns, theirs):
                    text, record = self._pair(self.results.get((row.label, split)), key, value)
                    cells.append(text)
                    records.append({"split": split, "model": row.label, **record})
                rows.append(cells)
        return header, rows, records

    def _mp(self) -> tuple[list[str], list[list[str]], list[dict[str, Any]]]:
        names, units = _names(), _units()
        row = self.exp.rows[0]
        header = ["Metric"] + [split_title(s) for s in EVAL_SPLITS]
        rows, records = [], []
        for k, key in enumerate(self.exp.columns):
            cells = [f"{names[key]} ({units[key]})" if units[key] else names[key]]
            for split in EVAL_SPLITS:
                theirs = row.dissertation.get(split)
                text, record = self._pair(self.results.get((row.label, split)), key, theirs[k] if theirs else None)
                cells.append(text)
                records.append({"split": split, "model": row.label, **record})
            rows.append(cells)
        return header, rows, records

    def _stats(self) -> tuple[list[str], list[list[str]], list[dict[str, Any]]]:
        from vnla_tools.report.dataset_tables import HEADER, dataset_tables

        ours = {}
        for table in dataset_tables(self.root):
            if table.name == self.exp.stats_table:
                ours = {(r["dataset"], r["split"]): r for r in table.records}
        rows, records = [], []
        for dataset, split, count, mean in self.exp.stats_numbers:
            mine = ours.get((dataset, split))
            n = f"{mine['data_points']:,}" if mine else "–"
            m = mine["mean_trajectory_length"] if mine else None
            rows.append(
                [dataset, split_title(split), f"{n} / {count:,}", f"{'–' if m is None else f'{m:.2f}'} / {mean:.2f}"]
            )
            records.append(
                {
                    "dataset": dataset,
                    "split": split,
                    "toolkit_data_points": mine["data_points"] if mine else None,
                    "dissertation_data_points": count,
                    "toolkit_mean_trajectory_length": m,
                    "dissertation_mean_trajectory_length": mean,
                }
            )
        return list(HEADER), rows, records

    def _figure(self) -> tuple[list[str], list[list[str]], list[dict[str, Any]]]:
        from vnla_tools.com import default_prefix
        from vnla_tools.com.outputs import ComPaths

        if self.exp.layout == "com_figure":
            variant, norm = self.exp.com[0]
            source = ComPaths(default_prefix(self.root, variant, norm)).png
        else:
            found = sorted((self.out / "reports" / "figures").glob("*_test_help.png"))
            if not found:
                raise DataError("the report drew no help-request figure (no help requests)", path=self.out / "reports")
            source = found[0]
        target = self.out / f"figure_{self.exp.id[3:]}.png"
        write_bytes(target, source.read_bytes())
        self.files.append(target)
        shown = source.relative_to(self.out) if source.is_relative_to(self.out) else source
        return ["Figure", "Drawn from"], [[f"![{self.exp.title}]({target.name})", f"`{shown}`"]], []


def reproduce_stages(
    table: str, out: str | Path, quick: bool = False, device: str = "cpu", data: str | Path | None = None, seed: int = 0
) -> tuple[list[tuple[str, Callable[[], Any]]], _Chain]:
    """The stages of one reproduction in order, and the chain whose ``compare`` writes the table."""
    exp = experiment(table)
    if exp.unavailable:
        raise DataError(f"table {table} cannot be reproduced: {exp.unavailable}", field="table")
    chain = _Chain(exp, Path(out), quick, device, None if data is None else Path(data), seed)
    stages = chain.data_stages()
    if exp.layout in ("original", "mp", "help_figure"):
        stages += chain.agent_stages()
    if exp.layout != "com_figure":
        stages.append(("report", chain.report))
    stages.append((f"compare with the dissertation -> table_{table}.md", chain.compare))
    return stages, chain


def run_reproduce(
    table: str,
    out: str | Path,
    quick: bool = False,
    device: str = "cpu",
    data: str | Path | None = None,
    seed: int = 0,
    echo: Callable[[str], None] = print,
) -> ReproduceResult:
    """Run every stage of ``table``'s reproduction into ``out`` (see module docstring)."""
    out = Path(out)
    if out.resolve() == (Path.cwd() / "reports").resolve():
        raise DataError("choose an output folder other than ./reports", path=out)
    check_output_dir(out, what="reproduction folder")
    stages, chain = reproduce_stages(table, out, quick, device, data, seed)
    timings: dict[str, float] = {}
    for k, (name, work) in enumerate(stages, start=1):
        started = time.perf_counter()
        echo(f"reproduce {table} [{k}/{len(stages)}] {name} ...")
        work()
        timings[name] = time.perf_counter() - started
        echo(f"reproduce {table} [{k}/{len(stages)}] {name}: done in {timings[name]:.1f} s")
    return ReproduceResult(out, out / f"table_{table}.md", timings, chain.files)


__all__ = [
    "Experiment",
    "Preset",
    "QUICK",
    "FULL",
    "ReproduceResult",
    "Row",
    "experiment",
    "experiments",
    "reproduce_stages",
    "run_reproduce",
]
