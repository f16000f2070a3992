"""Find evaluated runs: every folder holding an ``episodes.parquet``, grouped by the run it belongs to.

A run folder holds ``config.json`` and its evaluation outputs ``eval/<split>/episodes.parquet``
(+ ``metrics.json``). Discovery is tolerant: an ``episodes.parquet`` anywhere below a given folder
counts; it belongs to the nearest enclosing folder with a ``config.json`` (not above the given
folder), else to the folder above ``eval/`` when it sits in ``eval/<split>/``, else to its own folder.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from vnla_tools.errors import DataError
from vnla_tools.io.jsonfile import read_json_object
from vnla_tools.metrics import ORIGINAL_TYPES

EPISODES_FILE = "episodes.parquet"
CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.json"
MANIFEST_FILE = "manifest.json"
DEFAULT_RUNS_DIR = Path("runs")


@dataclass
class Run:
    """One run: its folder, config, and the episode files of its evaluations."""

    name: str  # path of the run folder relative to the folder it was found in (posix)
    path: Path
    config: dict[str, Any]
    episode_files: list[Path] = field(default_factory=list)
    policy: str | None = None  # the evaluated policy, set when the run was split into groups
    tag: str | None = None  # what tells this group apart from the run's others (policy and/or task type)

    @property
    def slug(self) -> str:
        """File-name-safe form of :attr:`name`."""
        return re.sub(r"[^A-Za-z0-9._-]+", "_", self.name).strip("_") or "run"

    @property
    def label(self) -> str:
        """Row label in tables: the config's ``label`` when given, else the run name (+ group tag)."""
        base = self.name if self.tag is None else self.name.rsplit(" [", 1)[0]
        value = self.config.get("label")
        if isinstance(value, str) and value:
            base = value
        return base if self.tag is None else f"{base} ({self.tag})"

    def manifest(self) -> dict[str, Any]:
        """The run's ``manifest.json`` (written by ``vnla train``), ``{}`` when absent."""
        path = self.path / MANIFEST_FILE
        return read_json_object(path, "run file") if path.is_file() else {}

    def recorded_metrics(self) -> list[dict[str, Any]]:
        """The ``metrics.json`` files beside the episode files (those that parse as JSON objects)."""
        found = []
        for episodes in self.episode_files:
            path = episodes.parent / METRICS_FILE
            if path.is_file():
                found.append(read_json_object(path, "run file"))
        return found


def _run_folder(episodes: Path, top: Path) -> Path:
    folder = episodes.parent
    for candidate in [folder, *folder.parents]:
        if (candidate / CONFIG_FILE).is_file():
            return candidate
        if candidate == top:
            break
    if folder.parent.name == "eval" and folder.parent != top:
        return folder.parent.parent
    return folder


def discover_runs(dirs: Sequence[str | Path] | None = None) -> list[Run]:
    """Runs under ``dirs`` (default ``./runs``), sorted by name; a missing folder is a DataError."""
    tops = [Path(d) for d in (dirs or [DEFAULT_RUNS_DIR])]
    runs: dict[Path, Run] = {}
    for top in tops:
        if not top.is_dir():
            raise DataError(
                "runs folder does not exist (train and evaluate first: `vnla train`, "
                "`vnla evaluate --run RUN`; or `vnla demo`)",
                path=top,
            )
        for episodes in sorted(top.rglob(EPISODES_FILE)):
            folder = _run_folder(episodes, top)
            key = folder.resolve()
            if key not in runs:
                rel = folder.relative_to(top).as_posix() if folder != top else ""
                name = rel if rel and rel != "." else (folder.resolve().name or "run")
                config_path = folder / CONFIG_FILE
                config = read_json_object(config_path, "run file") if config_path.is_file() else {}
                runs[key] = Run(name, folder, config)
            runs[key].episode_files.append(episodes)
    named: dict[str, Run] = {}
    for run in sorted(runs.values(), key=lambda r: (r.name, str(r.path))):
        base, k = run.name, 2
        while run.name in named:  # same relative name under two given folders
            run.name = f"{base}-{k}"
            k += 1
        named[run.name] = run
    return list(named.values())


def read_episodes(path: str | Path) -> pd.DataFrame:
    """One ``episodes.parquet`` as a DataFrame (a DataError names the file when it cannot be read)."""
    path = Path(path)
    try:
        return pq.read_table(path).to_pandas()
    except (OSError, pa.ArrowException) as exc:
        raise DataError(f"cannot read episode table ({exc})", path=path) from None


def _file_frames(run: Run) -> list[pd.DataFrame]:
    frames = []
    for path in run.episode_files:
        frame = read_episodes(path)
        for column in ("split", "policy", "task_type"):
            if column not in frame.columns:
                raise DataError(f"episode table has no {column} column", path=path, field=column)
        frames.append(frame)
    return frames


def run_episodes(run: Run) -> pd.DataFrame:
    """All episodes of a run, in file order; a file without split/policy/task_type is a DataError."""
    frames = _file_frames(run)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _family(frame: pd.DataFrame) -> str:
    """A file's task family: its multi-priority type(s), else its original type(s). Original items
    inside an MP file (transformed originals) stay with the MP items (docs/reference/metrics.md §2, mixed files)."""
    types = set(frame["task_type"].astype(str))
    mp = sorted(types - set(ORIGINAL_TYPES))
    return ",".join(mp or sorted(types))


def run_groups(run: Run) -> list[tuple[Run, pd.DataFrame]]:
    """A run's episodes as one (run, episodes) pair per evaluated policy and task family.

    A run evaluated with the model and, say, the teacher, or on its own tasks and on NoRoom MP
    tasks, becomes one group each, named ``name [policy family]`` (only the parts that differ).
    """
    keyed: dict[tuple[str, str], list[pd.DataFrame]] = {}
    for frame in _file_frames(run):
        family = _family(frame)
        for policy in sorted(frame["policy"].astype(str).unique()):
            keyed.setdefault((policy, family), []).append(frame[frame["policy"] == policy])
    if len(keyed) <= 1:
        return [(run, pd.concat(next(iter(keyed.values())), ignore_index=True) if keyed else pd.DataFrame())]
    policies = {p for p, _ in keyed}
    families = {f for _, f in keyed}
    groups = []
    for (policy, family), parts in sorted(keyed.items()):
        tag = " ".join(([policy] if len(policies) > 1 else []) + ([family] if len(families) > 1 else []))
        sub = Run(f"{run.name} [{tag}]", run.path, run.config, list(run.episode_files), policy, tag)
        groups.append((sub, pd.concat(parts, ignore_index=True)))
    return groups
