"""Everything an agent run reads from a data root: tasks per split, graphs, features, vocabulary, rooms."""

from __future__ import annotations

import hashlib
import sys
from collections.abc import Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from vnla_tools.agent.config import AgentConfig
from vnla_tools.agent.multipriority import MP_TOKENS, file_task_kind, mix_training_tasks, mp_task_file
from vnla_tools.agent.tasks import (
    AgentTask,
    eval_time_budget,
    eval_time_budget_table,
    tasks_from_items,
    train_time_budget,
)
from vnla_tools.agent.vocab import Vocab, build_vocab, read_vocab, subgoal_vocab
from vnla_tools.camera import NUM_VIEWS
from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import NavGraph, load_graphs
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.features import open_feature_store
from vnla_tools.io.panorama_regions import panorama_region_table
from vnla_tools.io.tasks import check_viewpoints, read_tasks, resolve_task_file
from vnla_tools.nav.sim import BatchSimulator, NavTables


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


DENSE_LIMIT = 512 * 1024**2


class DenseFeatures:
    """Every view's feature of the simulator's scans gathered once into one [N·36, D] float32 table."""

    def __init__(self, store: Any, tables: NavTables) -> None:
        self.store = store
        self.dim = store.dim
        self.tables = tables
        parts = []
        for s, scan in enumerate(tables.scans):
            n = int(tables.scan_offset[s + 1] - tables.scan_offset[s])
            vp = np.repeat(np.arange(n), NUM_VIEWS)
            view = np.tile(np.arange(NUM_VIEWS), n)
            parts.append(store.features([scan] * len(vp), vp, view))
        self.table = np.concatenate(parts).astype(np.float32)

    def features_at(self, global_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        """Features [B, D] by simulator global row and view index."""
        return self.table[np.asarray(global_ix) * NUM_VIEWS + np.asarray(view_index)]

    def features(self, scans: Sequence[str], viewpoint_ix: np.ndarray, view_index: np.ndarray) -> np.ndarray:
        return self.store.features(scans, viewpoint_ix, view_index)


class AgentData:
    """Lazy access to one data root for a config (task kind, feature size, episode length)."""

    def __init__(
        self,
        root: DataRoot,
        config: AgentConfig,
        task_files: dict[str, Path] | None = None,
        tasks_dir: Path | None = None,
    ) -> None:
        self.root = root
        self.config = config
        self.kind = config.data.task_kind
        self.task_files = dict(task_files or {})
        self.tasks_dir = None if tasks_dir is None else Path(tasks_dir)
        self._tasks: dict[str, list[AgentTask]] = {}
        self._graphs: dict[str, NavGraph] = {}  # the simulator's scans, in the order they were added
        self._loaded: dict[str, NavGraph] = {}  # every graph read for a task file
        self._tables: NavTables | None = None
        self._rooms: dict[str, tuple[dict[str, str], dict[str, int]]] = {}

    def task_file(self, split: str) -> Path:
        if split in self.task_files:
            return self.task_files[split]
        if self.config.mp.tasks:
            return mp_task_file(self.root, self.config.mp.tasks, split, self.tasks_dir)
        path = self.root.task_file(self.kind, split)
        return resolve_task_file(path if self.tasks_dir is None else self.tasks_dir / path.name)

    def mixes_original(self, split: str) -> bool:
        """Whether ``split`` mixes original training episodes into the multi-priority ones (``mix_original``)."""
        return split == "train" and bool(self.config.mp.mix_original) and split not in self.task_files

    def tasks(self, split: str) -> list[AgentTask]:
        """The split's episodes; every scan and viewpoint of the file is checked against the graphs."""
        if split not in self._tasks:
            path = self.task_file(split)
            tasks = self._read(path, file_task_kind(path, self.kind))
            if self.mixes_original(split):
                original = self._read(resolve_task_file(self.root.task_file(self.kind, split)), self.kind)
                tasks = mix_training_tasks(
                    tasks,
                    original,
                    float(self.config.mp.mix_original),
                    int(self.config.mp.mix_total),
                    int(self.config.training.seed),
                )
            self._tasks[split] = tasks
        return self._tasks[split]

    def _read(self, path: Path, kind: str) -> list[AgentTask]:
        """Episodes of one task file, every scan and viewpoint checked against the graphs first."""
        items = read_tasks(path)
        if not items:
            raise DataError("task file holds no tasks", path=path)
        for scan in sorted({item["scan"] for item in items} - set(self._loaded)):
            if self.root.connectivity_file(scan).exists():
                self._loaded.update(load_graphs(self.root, [scan]))
        check_viewpoints(items, self._loaded, path)
        try:
            return tasks_from_items(items, kind)
        except DataError as exc:
            raise DataError(exc.message, path=path, field=exc.field) from None

    def manifest(self, splits: Sequence[str]) -> dict[str, Any]:
        """Data manifest: the data root, the SHA-256 of every task file used (and a float16 feature store)."""
        files: dict[str, dict[str, Any]] = {
            s: {"path": str(self.task_file(s)), "sha256": file_sha256(self.task_file(s))} for s in splits
        }
        for s in splits:
            if self.mixes_original(s):
                original = self.root.task_file(self.kind, s)
                files[s]["mixed_with"] = {
                    "path": str(original),
                    "sha256": file_sha256(original),
                    "mix_original": self.config.mp.mix_original,
                    "episodes": len(self.tasks(s)),
                }
        out: dict[str, Any] = {"data_root": str(self.root.path), "task_files": files}
        if self.root.features_dtype != "float32":
            out["features_dtype"] = self.root.features_dtype
        return out

    def load_scans(self, splits: Sequence[str]) -> None:
        """Load the graphs of every scan used by ``splits`` and build the shared simulator tables."""
        scans = sorted({t.scan for s in splits for t in self.tasks(s)} - set(self._graphs))
        if scans:
            self._graphs.update({scan: self._loaded[scan] for scan in scans})
            self._tables = NavTables.build(self._graphs)
            self.__dict__.pop("features", None)  # rebuild the dense table for the new scans

    @property
    def graphs(self) -> dict[str, NavGraph]:
        return self._graphs

    @property
    def tables(self) -> NavTables | None:
        """The simulator tables of the loaded scans (None before :meth:`load_scans`)."""
        return self._tables

    def use_features(self, features: Any) -> None:
        """Serve ``features`` (the same views, e.g. a device-resident table) instead of the store until scans change."""
        self.__dict__["features"] = features

    def simulator(self) -> BatchSimulator:
        if self._tables is None:
            raise DataError("no scans loaded", field="scans")
        return BatchSimulator(self._tables)

    @cached_property
    def features(self) -> Any:
        """The feature store; a dense in-memory table of every loaded view when it fits in ``DENSE_LIMIT`` bytes."""
        store = open_feature_store(self.root, dim=self.config.model.img_feature_size)
        if store.dim != self.config.model.img_feature_size:
            raise DataError(
                f"feature store has dim {store.dim}, config img_feature_size {self.config.model.img_feature_size}"
            )
        if self._tables is not None and len(self._tables.local_ix) * NUM_VIEWS * store.dim * 4 <= DENSE_LIMIT:
            return DenseFeatures(store, self._tables)
        return store

    def build_vocab(self) -> Vocab:
        """``<root>/<kind>/train_vocab.txt`` if present, else built from the train split; subgoal vocab merged."""
        path = self.root.path / self.kind / "train_vocab.txt"
        if path.exists():
            base = read_vocab(path)
        else:
            base = build_vocab((t.instruction for t in self.tasks("train")), self.config.data.min_word_count)
        if self.config.mp.tasks:
            base = base.merged(MP_TOKENS)
        return base.merged(subgoal_vocab(self.config.episode.advisor).tokens[3:])

    @cached_property
    def eval_budget_table(self) -> dict[tuple[str, ...], float]:
        return eval_time_budget_table(self.tasks("train"), self.config.episode.max_episode_length)

    def time_budgets(self, tasks: Sequence[AgentTask], rule: str) -> list[int]:
        """Per-task time budgets by ``rule``: ``train`` (the item's trajectories), ``eval`` (train-split
        table, docs/reference/oracles.md §5) or ``max`` (max_episode_length, e.g. to check the teacher reaches every goal)."""
        max_len = self.config.episode.max_episode_length
        if rule == "eval":
            return [eval_time_budget(t, self.eval_budget_table, max_len) for t in tasks]
        if rule == "train":
            return [train_time_budget(t, max_len) for t in tasks]
        if rule == "max":
            return [max_len] * len(tasks)
        raise DataError(f"unknown time budget rule '{rule}' (expected train, eval or max)", field="time_budget")

    def rooms(self, scan: str) -> tuple[dict[str, str], dict[str, int]]:
        """(viewpoint -> room letter, viewpoint -> region index); empty when the scan has no house data."""
        if scan not in self._rooms:
            try:
                table = panorama_region_table(self.root, scan)
                self._rooms[scan] = (
                    dict(zip(table["viewpoint"], table["label"])),
                    dict(zip(table["viewpoint"], (int(r) for r in table["region_index"]))),
                )
            except DataError as exc:
                print(f"vnla: warning: no rooms for scan {scan} ({exc.message})", file=sys.stderr)
                self._rooms[scan] = ({}, {})
        return self._rooms[scan]
