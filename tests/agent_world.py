"""A tiny hand-made navigation world for the agent tests (no generated data needed)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from nav_helpers import chain_edges, make_graph

from vnla_tools.io.connectivity import NavGraph


def corridor_graph(n: int = 8, spacing: float = 1.5, scan: str = "corridor") -> NavGraph:
    """n viewpoints on the +y axis, each linked to its neighbours (ids v0..v{n-1})."""
    positions = np.zeros((n, 3))
    positions[:, 1] = np.arange(n) * spacing
    return make_graph(positions, chain_edges(n), scan=scan, ids=[f"v{i}" for i in range(n)])


class ConstantFeatures:
    """Feature store stand-in: the feature is a one-hot of (viewpoint, view) folded into ``dim``."""

    def __init__(self, dim: int = 8) -> None:
        self.dim = dim

    def features(self, scans, viewpoint_ix, view_index) -> np.ndarray:
        out = np.zeros((len(viewpoint_ix), self.dim), dtype=np.float32)
        out[np.arange(len(viewpoint_ix)), (np.asarray(viewpoint_ix) * 36 + np.asarray(view_index)) % self.dim] = 1.0
        return out


def make_tiny_root(folder):
    """A 4-house generated world with a few AskNav tasks per split (about 5 s)."""
    from vnla_tools.io.dataroot import DataRoot
    from vnla_tools.tasks.original import generate_original_tasks, parse_sizes
    from vnla_tools.world.make import make_world

    make_world(folder, houses=4, seed=3, feature_dim=16)
    root = DataRoot(folder)
    sizes = parse_sizes("train=24,val_seen=6,val_unseen=8,test_seen=6,test_unseen=8")
    generate_original_tasks(root, seed=1, kinds=["asknav"], tasks_per_house=sizes, workers=1, progress=False)
    return root


TINY_CONFIG = {
    "base": "cpu_default",
    "img_feature_size": 16,
    "word_embed_size": 8,
    "hidden_size": 16,
    "ask_hidden_size": 8,
    "nav_embed_size": 4,
    "ask_embed_size": 4,
    "budget_embed_size": 4,
    "batch_size": 8,
    "n_iters": 4,
    "log_every": 2,
    "save_every": 2,
    "val_max_tasks": 6,
}


def write_tiny_config(folder: Path) -> Path:
    """``folder/tiny.json``: :data:`TINY_CONFIG` as a config file; returns its path."""
    path = Path(folder) / "tiny.json"
    path.write_text(json.dumps(TINY_CONFIG))
    return path
