"""Find evaluated runs: every folder holding an ``episodes.parquet``, grouped by the run it belongs to.

A run folder holds ``config.json`` and its evaluation outputs ``eval/<split>/episodes.parquet``
(+ ``metrics.json``). Discovery is tolerant: an ``episodes.parquet`` anywhere below a given folder
counts; it belongs to the nearest enclosing folder with a ``config.json`` (not above the given
folder), else to the folder above ``eval/`` when it sits in ``eval/<split>/``, else to its own folder.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from vnla_tools.errors import DataError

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
    policy: str | None = None  # set when the run's evaluations hold several policies (one Run each)

    @property
    def slug(self) -> str:
        """File-name-safe form of :attr:`name`."""
        return re.sub(r"[^A-Za-z0-9._-]+", "_", self.name).strip("_") or "run"

    @property
    def label(self) -> str:
        """Row label in tables: the config's ``label`` when given, else the run name (+ policy)."""
        base = self.name if self.policy is None else self.name.rsplit(" [", 1)[0]
        for key in ("label",):
            value = self.config.get(key)
            if isinstance(value, str) and value:
                base = value
                break
        return base if self.policy is None else f"{base} ({self.policy})"

    def manifest(self) -> dict[str, Any]:
        """The run's ``manifest.json`` (written by ``vnla train``), ``{}`` when absent."""
        path = self.path / MANIFEST_FILE
        return _read_json(path) if path.is_file() else {}

    def recorded_metrics(self) -> list[dict[str, Any]]:
        """The ``metrics.json`` files beside the episode files (those that parse as JSON objects)."""
        found = []
        for episodes in self.episode_files:
            path = episodes.parent / METRICS_FILE
            if path.is_file():
                found.append(_read_json(path))
        return found


def _read_json(path: Path) -> dict[str, Any]:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DataError(f"invalid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    if not isinstance(value, dict):
        raise DataError("expected a JSON object", path=path)
    return value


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
            raise DataError("runs folder does not exist", path=top)
        for episodes in sorted(top.rglob(EPISODES_FILE)):
            folder = _run_folder(episodes, top)
            key = folder.resolve()
            if key not in runs:
                rel = folder.relative_to(top).as_posix() if folder != top else ""
                name = rel if rel and rel != "." else (folder.resolve().name or "run")
                config_path = folder / CONFIG_FILE
                config = _read_json(config_path) if config_path.is_file() else {}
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


def run_episodes(run: Run) -> pd.DataFrame:
    """All episodes of a run, in file order; a file without a ``split`` column is a DataError."""
    frames = []
    for path in run.episode_files:
        frame = read_episodes(path)
        if "split" not in frame.columns:
            raise DataError("episode table has no split column", path=path, field="split")
        frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def split_by_policy(run: Run, episodes: pd.DataFrame) -> list[tuple[Run, pd.DataFrame]]:
    """One (run, episodes) pair per evaluated policy: a run evaluated with the model and, say, the
    teacher or a random walk becomes one table row per policy (``name [policy]``)."""
    if "policy" not in episodes.columns or episodes["policy"].nunique() <= 1:
        return [(run, episodes)]
    parts = []
    for policy in sorted(episodes["policy"].astype(str).unique()):
        sub = Run(f"{run.name} [{policy}]", run.path, run.config, list(run.episode_files), policy)
        parts.append((sub, episodes[episodes["policy"] == policy].reset_index(drop=True)))
    return parts
