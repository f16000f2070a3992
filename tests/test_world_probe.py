"""The synthetic features carry the intended signal: linear probes trained on training-split views
predict the room label and object presence of held-out (val/test house) views well above chance."""

from __future__ import annotations

import numpy as np
from world_helpers import small_world

from vnla_tools.io.connectivity import load_graphs
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.features import open_feature_store


def _views(root: DataRoot, splits: tuple[str, ...], per_scan: int, rng: np.random.Generator):
    graphs = load_graphs(root)
    scans, vps, views = [], [], []
    for split in splits:
        for scan in root.split_scans(split):
            n = graphs[scan].num_viewpoints
            rows = rng.choice(n * 36, size=min(per_scan, n * 36), replace=False)
            scans += [scan] * len(rows)
            vps.append(rows // 36)
            views.append(rows % 36)
    return np.array(scans), np.concatenate(vps), np.concatenate(views)


def _ridge(x: np.ndarray, y: np.ndarray, lam: float = 10.0) -> np.ndarray:
    xb = np.hstack([x, np.ones((len(x), 1))])
    return np.linalg.solve(xb.T @ xb + lam * np.eye(xb.shape[1]), xb.T @ y)


def _apply(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.hstack([x, np.ones((len(x), 1))]) @ w


def _data():
    root = DataRoot(small_world())
    store = open_feature_store(root)
    rng = np.random.default_rng(0)
    train = _views(root, ("train",), 900, rng)
    held = _views(root, ("val", "test"), 900, rng)
    return store, train, held


def test_room_label_probe_well_above_chance() -> None:
    store, train, held = _data()
    x_train, x_held = store.features(*train), store.features(*held)
    _, room_train = store.view_contents(*train)
    _, room_held = store.view_contents(*held)
    w = _ridge(x_train, np.eye(31)[room_train])
    accuracy = (_apply(w, x_held).argmax(axis=1) == room_held).mean()
    majority = (room_held == np.bincount(room_train, minlength=31).argmax()).mean()
    assert accuracy > 0.6 and accuracy > majority + 0.35, (accuracy, majority)


def test_object_in_view_probe_above_chance() -> None:
    store, train, held = _data()
    x_train, x_held = store.features(*train), store.features(*held)
    seen_train, seen_held = store.labels_in_view(*train), store.labels_in_view(*held)
    common = np.argsort(-seen_train.mean(axis=0))[:20]
    w = _ridge(x_train, seen_train[:, common].astype(float))
    predicted = _apply(w, x_held) > 0.5
    balanced = []
    for j, label in enumerate(common):
        y = seen_held[:, label]
        if y.any() and not y.all():
            balanced.append(0.5 * (predicted[y, j].mean() + (~predicted[~y, j]).mean()))
    assert len(balanced) >= 10
    assert np.mean(balanced) > 0.7 and np.min(balanced) > 0.55, balanced
