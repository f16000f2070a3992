"""``vnla report``: tables, figures, episode maps and an ``index.md`` for every evaluated run.

Metrics are recomputed from each run's ``episodes.parquet`` (the evaluator's ``metrics.json`` only
supplies the success radius and comparison it used). The output folder must be new, empty, or one
an earlier report wrote: ``report.json`` lists every file written with its SHA-256. Every file is
written atomically; a file the previous report wrote, not produced again and unchanged since, is
removed; nothing else is ever removed. Same inputs -> same bytes.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from vnla_tools.com.figures import plot_com_heatmap
from vnla_tools.com.outputs import ComPaths, load_com
from vnla_tools.dataroot import run_data_root
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import atomic_output, dumps_json, write_bytes, write_text
from vnla_tools.io.connectivity import NavGraph, load_graphs
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.outputs import check_output_dir
from vnla_tools.metrics import (
    COMPARISONS,
    MetricOptions,
    ask_reason_breakdown,
    help_histogram,
    jsonable,
    per_episode,
    summarize_seeds,
)
from vnla_tools.report.curves import curves_from_intermediate, curves_from_metrics_csv, plot_training_curves
from vnla_tools.report.dataset_tables import dataset_tables
from vnla_tools.report.discover import Run, discover_runs, run_groups
from vnla_tools.report.figures import plot_help_histogram, plot_reason_breakdown
from vnla_tools.report.maps import plot_episode_map, sample_episodes, viewpoint_rooms
from vnla_tools.report.tables import (
    CELL_WORDS,
    ORIGINAL_COLUMNS,
    Table,
    check_cells,
    mp_table,
    original_table,
    split_order,
    split_parts,
    split_title,
    to_csv,
    to_latex,
    to_markdown,
)

MANIFEST = "report.json"
DATA_KEYS = ("data_root", "data", "data_dir")
CURVE_FILES = ("metrics.csv", "intermediate_scores.txt")  # toolkit trainer, original VNLA


@dataclass
class RunReport:
    """What the report computed for one run."""

    run: Run
    radius: float
    comparison: str
    summaries: dict[str, dict[str, Any]]  # split -> summarize_seeds output
    figures: list[tuple[str, Path]] = field(default_factory=list)  # (caption, path)
    maps: list[tuple[str, Path]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class ReportResult:
    """Paths written by :func:`build_report`."""

    out: Path
    index: Path
    files: list[Path]
    runs: list[str]
    tables: list[str]
    notes: list[str]


def _data_root(run: Run, data: Path | None) -> DataRoot | None:
    """``--data``, else the root the run's config or ``manifest.json`` names, else the environment or ``./data``."""
    recorded = run.manifest().get("data")
    values = [run.config.get(key) for key in DATA_KEYS]
    if isinstance(recorded, dict):
        values.append(recorded.get("data_root"))
    named = [Path(v) for v in values if isinstance(v, str) and v]
    return run_data_root(data, [c for p in named for c in (p, run.path / p)])


def _scoring(run: Run, radius: float | None, comparison: str | None) -> MetricOptions:
    """The given radius / comparison, else what the run's evaluation recorded, else the defaults."""
    recorded = run.recorded_metrics()
    if radius is None:
        radius = next((float(m["radius"]) for m in recorded if isinstance(m.get("radius"), (int, float))), None)
    if radius is None and isinstance(run.config.get("success_radius"), (int, float)):
        radius = float(run.config["success_radius"])
    if comparison is None:
        comparison = next((m["comparison"] for m in recorded if m.get("comparison") in COMPARISONS), None)
    default = MetricOptions()
    return MetricOptions(default.radius if radius is None else radius, comparison or default.comparison)


def _com_source(run: Run, root: DataRoot | None) -> Path | None:
    """The COM ``.pt`` file the run's model used, as ``vnla train`` recorded it in ``manifest.json``."""
    recorded = run.manifest().get("com_matrix")
    name = recorded.get("file") if isinstance(recorded, dict) else None
    if not isinstance(name, str) or not name:
        return None
    given = Path(name)
    candidates = [given] if given.is_absolute() else [given, run.path / given]
    if root is not None and not given.is_absolute():
        candidates.append(root.path / given)
    return next((c for c in candidates if c.is_file()), None)


def _phases(splits: Sequence[str]) -> dict[str, list[str]]:
    """phase -> its splits, in order (``test`` -> [test_seen, test_unseen])."""
    phases: dict[str, list[str]] = {}
    for split in splits:
        phases.setdefault(split_parts(split)[0], []).append(split)
    return phases


def _report_run(
    run: Run,
    episodes: pd.DataFrame,
    out: Path,
    data: Path | None,
    radius: float | None,
    comparison: str | None,
    maps_per_outcome: int,
    map_seed: int,
    written: list[Path],
    first_group: bool = True,
) -> RunReport:
    scoring = _scoring(run, radius, comparison)
    radius, comparison = scoring.radius, scoring.comparison
    root = _data_root(run, data)
    graphs: dict[str, NavGraph] | None = None
    notes: list[str] = []
    if root is not None:
        graphs = load_graphs(root, sorted(episodes["scan"].astype(str).unique()))
    else:
        notes.append(
            "no data root with connectivity graphs (--data, the run's config or manifest, "
            "$VNLA_DATA_DIR, $PT_DATA_DIR, ./data): no episode maps"
        )
    splits = sorted(episodes["split"].astype(str).unique(), key=split_order)
    by_split = {s: episodes[episodes["split"] == s].reset_index(drop=True) for s in splits}
    summaries = {s: summarize_seeds(by_split[s], radius, comparison, graphs=graphs) for s in splits}
    report = RunReport(run, radius, comparison, summaries, notes=notes)
    for split, summary in summaries.items():
        path = out / "metrics" / run.slug / f"{split}.json"
        write_text(path, dumps_json(jsonable(summary)))
        written.append(path)

    for phase, members in _phases(splits).items():
        hists = {split_title(s): help_histogram(by_split[s]) for s in members}
        if not any(h["n_asks"] for h in hists.values()):
            notes.append(f"{phase}: no help requests, no histogram")
            continue
        path = out / "figures" / f"{run.slug}_{phase}_help.png"
        plot_help_histogram(hists, path, f"Percentage of help requests over normalised time\n{run.label}")
        report.figures.append((f"Help requests over normalised time, {run.label} ({split_title(phase)})", path))
        written.append(path)
        reasons = {split_title(s): ask_reason_breakdown(by_split[s]) for s in members}
        if any(r["n_recorded"] for r in reasons.values()):
            path = out / "figures" / f"{run.slug}_{phase}_reasons.png"
            plot_reason_breakdown(reasons, path, f"Help requests by the asking teacher's reason: {run.label}")
            report.figures.append((f"Help requests by asking reason, {run.label} ({split_title(phase)})", path))
            written.append(path)
        else:
            notes.append(f"{phase}: no asking reasons recorded")

    trained = (run.policy is None or run.policy.startswith("model")) and first_group
    curve_file = next((run.path / n for n in CURVE_FILES if (run.path / n).is_file()), None)
    if trained and curve_file is not None:
        reader = curves_from_metrics_csv if curve_file.suffix == ".csv" else curves_from_intermediate
        x_label, curves, x = reader(curve_file)
        if curves and x:
            path = out / "figures" / f"{run.slug}_training.png"
            plot_training_curves(curves, x, x_label, path, f"Validation during training: {run.label}")
            report.figures.append((f"Training curves, {run.label} ({curve_file.name})", path))
            written.append(path)

    com = _com_source(run, root) if trained else None
    if com is not None:
        path = out / "figures" / f"{run.slug}_com.png"
        prefix = com.with_suffix("")
        built = ComPaths(prefix).png
        if built.is_file():  # build-com already drew this matrix's heatmap
            write_bytes(path, built.read_bytes())
        else:
            matrix, labels = load_com(com)
            with atomic_output(path) as tmp:
                plot_com_heatmap(matrix.numpy(), labels, tmp, title=f"COM used by {run.label} ({prefix.name})")
        report.figures.append((f"COM heatmap ({prefix.name})", path))
        written.append(path)
    elif run.manifest().get("com_matrix") and trained:
        notes.append("the run's manifest names a COM matrix but its file was not found: no heatmap")

    if graphs is not None and maps_per_outcome > 0:
        report.maps = _maps(run, episodes, splits, root, graphs, radius, comparison, out, maps_per_outcome, map_seed)
        written.extend(p for _, p in report.maps)
    return report


def _maps(
    run: Run,
    episodes: pd.DataFrame,
    splits: Sequence[str],
    root: DataRoot | None,
    graphs: dict[str, NavGraph],
    radius: float,
    comparison: str,
    out: Path,
    per_outcome: int,
    seed: int,
) -> list[tuple[str, Path]]:
    last_phase = split_parts(splits[-1])[0]
    pool = episodes[episodes["split"].map(lambda s: split_parts(str(s))[0] == last_phase)]
    pool = pool[pool["seed"] == pool["seed"].min()].reset_index(drop=True)
    scored = per_episode(pool, radius, comparison, graphs=graphs)
    maps = []
    rooms_by_scan: dict[str, dict[str, str]] = {}
    for position in sample_episodes(scored["task_success"].astype(bool).tolist(), per_outcome, seed):
        row = pool.iloc[position].to_dict()
        scan = str(row["scan"])
        if scan not in rooms_by_scan:
            rooms_by_scan[scan] = viewpoint_rooms(root, scan, episodes[episodes["scan"] == scan])
        outcome = "success" if scored.loc[position, "task_success"] else "failure"
        name = f"{row['split']}_{outcome}_{row['task_id']}_seed{row['seed']}".replace("/", "_")
        path = out / "maps" / run.slug / f"{name}.png"
        title = (
            f"{run.label} — task {row['task_id']} ({row['task_type']}, {row['split']}, seed {row['seed']}): "
            f"{outcome}, {len(row['trajectory']) - 1} steps, scan {scan}"
        )
        plot_episode_map(graphs[scan], row, rooms_by_scan[scan], path, title)
        maps.append((f"{outcome}: task {row['task_id']} ({row['split']})", path))
    return maps


def _tables(reports: Sequence[RunReport], cells: str = "std") -> list[Table]:
    original: dict[tuple[str, str], list[tuple[str, dict[str, Any]]]] = {}
    tables = []
    for rep in reports:
        per_phase: dict[tuple[str, str], dict[str, Any]] = {}
        for split, summary in rep.summaries.items():
            phase, _ = split_parts(split)
            per_phase.setdefault((summary["task_type"], phase), {})[split] = summary
        for (task_type, phase), by_split in sorted(per_phase.items()):
            if task_type in ORIGINAL_COLUMNS:
                original.setdefault((task_type, phase), []).append((rep.run.label, by_split))
            else:
                name = f"mp_{rep.run.slug}_{phase}"
                tables.append(mp_table(name, rep.run.label, task_type, by_split, cells))
    for (task_type, phase), models in sorted(original.items()):
        tables.append(original_table(f"{task_type}_{phase}", task_type, phase, models, cells))
    return sorted(tables, key=lambda t: t.name)


def _rel(path: Path, out: Path) -> str:
    return Path(os.path.relpath(path, out)).as_posix()


def _warm_start(run: Run, out: Path) -> str:
    """Where the run's weights started (the run-manifest's ``init_from``), or a dash."""
    entry = run.manifest().get("init_from")
    if not isinstance(entry, dict) or "checkpoint" not in entry:
        return "–"
    checkpoint = Path(entry["checkpoint"])
    return f"`{_rel(checkpoint.parent.parent, out)}` ({checkpoint.stem}, iteration {entry.get('iteration', '?')})"


def _index(out: Path, reports: Sequence[RunReport], tables: Sequence[Table], cells: str = "std") -> str:
    lines = [
        "# VNLA report",
        "",
        "Generated by `vnla report` from the runs' `episodes.parquet` files. "
        f"Rates in %, lengths in metres; a cell with several seeds reads {CELL_WORDS[cells]}. "
        "Per-split metrics (with 1.95·SEM) are in `metrics/<run>/<split>.json`.",
        "",
        "## Runs",
        "",
        "| run | folder | task types | splits | seeds | episodes | success radius | warm start (init_from) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for rep in reports:
        types = sorted({s["task_type"] for s in rep.summaries.values() if s["task_type"]})
        seeds = sorted({seed for s in rep.summaries.values() for seed in s["seeds"]})
        count = sum(m["num"] for s in rep.summaries.values() for m in s["per_seed"].values())
        lines.append(
            f"| {rep.run.label} | `{_rel(rep.run.path, out)}` | {', '.join(types)} | "
            f"{', '.join(rep.summaries)} | {len(seeds)} | {count} | d {rep.comparison} {rep.radius:g} m | "
            f"{_warm_start(rep.run, out)} |"
        )
    lines += ["", "## Tables", ""]
    for table in tables:
        stem = f"tables/{table.name}"
        lines += [
            f"### {table.name}",
            "",
            f"[Markdown]({stem}.md) · [LaTeX]({stem}.tex) · [CSV]({stem}.csv)",
            "",
            to_markdown(table),
        ]
    for rep in reports:
        lines += [f"## {rep.run.label}", ""]
        for caption, path in rep.figures:
            lines += [f"**{caption}**", "", f"![{caption}]({_rel(path, out)})", ""]
        if rep.maps:
            lines += ["Episode maps:", ""]
            lines += [f"- [{caption}]({_rel(path, out)})" for caption, path in rep.maps]
            lines.append("")
        for note in rep.notes:
            lines.append(f"- note: {note}")
        if rep.notes:
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _previous_files(out: Path) -> dict[str, str | None]:
    """Files the previous report in ``out`` wrote (name -> SHA-256; None where an older report kept no hash)."""
    path = out / MANIFEST
    try:
        files = json.loads(path.read_text(encoding="utf-8")).get("files", [])
    except (json.JSONDecodeError, AttributeError, UnicodeDecodeError):
        raise DataError(f"unreadable {MANIFEST}: not a report folder of `vnla report`", path=path) from None
    if isinstance(files, dict):
        return {f: h if isinstance(h, str) else None for f, h in files.items() if isinstance(f, str)}
    return {f: None for f in files if isinstance(f, str)}


def check_report_folder(out: str | Path) -> None:
    """``out`` must be writable and absent, empty, or a folder an earlier report wrote (it holds ``report.json``)."""
    out = Path(out)
    check_output_dir(out, what="report folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MANIFEST).is_file():
        raise DataError(
            f"folder holds files that `vnla report` did not write (no {MANIFEST}); choose a new or empty --out",
            path=out,
        )


def _remove_stale(out: Path, previous: dict[str, str | None], names: set[str]) -> list[str]:
    """Remove files the previous report wrote, does not write now and nobody changed since; notes for the rest."""
    notes = []
    for stale in sorted(set(previous) - names):
        target = out / stale
        if ".." in Path(stale).parts or Path(stale).is_absolute() or not target.is_file():
            continue
        if previous[stale] is not None and _sha256(target) == previous[stale]:
            target.unlink()
            if target.parent != out:
                with contextlib.suppress(OSError):  # its sub-folder (metrics/<run>, maps/<run>) once empty
                    target.parent.rmdir()
        else:
            notes.append(f"kept {stale}: written by an earlier report but changed since (or unrecorded)")
    return notes


def build_report(
    runs: Sequence[str | Path] | None = None,
    out: str | Path = "vnla-report",
    data: str | Path | None = None,
    radius: float | None = None,
    comparison: str | None = None,
    maps_per_outcome: int = 2,
    map_seed: int = 0,
    progress: Callable[[str], None] | None = None,
    cells: str = "std",
    dataset_stats: str | Path | None = None,
    lead_tables: Sequence[Table] = (),
) -> ReportResult:
    """Write the report of every run under ``runs`` (default ``./runs``) into ``out``.

    ``data`` is the data root for the episode maps (else the run's recorded root, ``$VNLA_DATA_DIR``,
    ``$PT_DATA_DIR``, ``./data``: :func:`vnla_tools.dataroot.run_data_root`); ``radius``/``comparison``
    override what each run's ``metrics.json`` recorded (else 2.0 m, ``<=``). ``cells``: ``std``
    (mean ± std over seeds), ``mean`` or ``sem`` (mean ± 1.95·SEM). ``dataset_stats``: a data root
    whose gen-tasks / gen-mp ``stats.csv`` files become Tables 4.4.1 and 4.4.6; with it a report
    may have no runs. ``lead_tables`` are placed first (the demo's targets).
    """
    out = Path(out)
    check_cells(cells)
    check_report_folder(out)
    previous = _previous_files(out) if (out / MANIFEST).is_file() else {}
    stats_tables = dataset_tables(DataRoot(Path(dataset_stats))) if dataset_stats is not None else []
    if dataset_stats is not None and not stats_tables:
        raise DataError(
            "no gen-tasks / gen-mp statistics (asknav/asknav_stats.csv, mp/<type>/stats.csv)", path=dataset_stats
        )
    found = discover_runs(runs) if runs or not stats_tables else []
    if not found and not stats_tables:
        where = ", ".join(str(r) for r in (runs or ["runs"]))
        raise DataError(f"no episodes.parquet found under {where}")
    written: list[Path] = []
    reports = []
    for folder in found:
        if progress is not None:
            progress(f"report: {folder.name}")
        drawn = False  # training curves and COM heatmap: once per run folder, with its first model group
        for run, episodes in run_groups(folder):
            trained = run.policy is None or run.policy.startswith("model")
            reports.append(
                _report_run(
                    run,
                    episodes,
                    out,
                    None if data is None else Path(data),
                    radius,
                    comparison,
                    maps_per_outcome,
                    map_seed,
                    written,
                    first_group=not drawn,
                )
            )
            drawn = drawn or trained
    tables = [*lead_tables, *_tables(reports, cells), *stats_tables]
    for table in tables:
        for suffix, render in ((".md", to_markdown), (".tex", to_latex), (".csv", to_csv)):
            path = out / "tables" / f"{table.name}{suffix}"
            write_text(path, render(table))
            written.append(path)
    index = out / "index.md"
    write_text(index, _index(out, reports, tables, cells))
    written.append(index)
    names = sorted({_rel(p, out) for p in written})
    kept = _remove_stale(out, previous, set(names))
    hashes = {name: _sha256(out / name) for name in names}
    write_text(
        out / MANIFEST, dumps_json({"tool": "vnla report", "files": hashes, "runs": [r.run.name for r in reports]})
    )
    notes = [f"{r.run.name}: {n}" for r in reports for n in r.notes] + kept
    return ReportResult(
        out, index, [out / n for n in names], [r.run.name for r in reports], [t.name for t in tables], notes
    )
