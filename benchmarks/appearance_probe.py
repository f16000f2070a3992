"""How much of a house's look is its own: linear probes on seen and unseen houses, with and without appearance.

Trains ridge probes (room letter; presence of the 20 most frequent object labels) on views of the
training houses, then scores them on other views of the same houses ("seen") and on views of the
val/test houses ("unseen"), once with the store's per-house appearance removed from its manifest
(a version-1 reading) and once with it. Prints both, and the unseen/seen ratios.

    python benchmarks/appearance_probe.py [--houses 6] [--seed 3] [--dim 256] [--views 1200]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from vnla_tools.io.connectivity import load_graphs
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.features import MANIFEST, SYNTHETIC_DIR, FeatureStore, open_feature_store
from vnla_tools.world.make import make_world

Views = tuple[np.ndarray, np.ndarray, np.ndarray]


def sample_views(root: DataRoot, scans: list[str], per_scan: int, rng: np.random.Generator) -> Views:
    """(scans, viewpoint indices, view indices) of ``per_scan`` random views of each scan."""
    graphs = load_graphs(root)
    names, vps, views = [], [], []
    for scan in scans:
        n = graphs[scan].num_viewpoints
        rows = rng.choice(n * 36, size=min(per_scan, n * 36), replace=False)
        names += [scan] * len(rows)
        vps.append(rows // 36)
        views.append(rows % 36)
    return np.array(names), np.concatenate(vps), np.concatenate(views)


def ridge(x: np.ndarray, y: np.ndarray, lam: float = 10.0) -> np.ndarray:
    xb = np.hstack([x, np.ones((len(x), 1))])
    return np.linalg.solve(xb.T @ xb + lam * np.eye(xb.shape[1]), xb.T @ y)


def predict(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.hstack([x, np.ones((len(x), 1))]) @ w


def probe(store: FeatureStore, train: Views, tests: dict[str, Views]) -> dict[str, tuple[float, float]]:
    """Per test set: (room accuracy, mean balanced object-in-view accuracy)."""
    x = store.features(*train)
    _, rooms = store.view_contents(*train)  # type: ignore[attr-defined]
    seen = store.labels_in_view(*train)
    common = np.argsort(-seen.mean(axis=0))[:20]
    w_room = ridge(x, np.eye(31)[rooms])
    w_obj = ridge(x, seen[:, common].astype(float))
    scores = {}
    for name, views in tests.items():
        xs = store.features(*views)
        _, truth = store.view_contents(*views)  # type: ignore[attr-defined]
        present = store.labels_in_view(*views)
        room_acc = float((predict(w_room, xs).argmax(axis=1) == truth).mean())
        guess = predict(w_obj, xs) > 0.5
        balanced = [
            0.5 * (guess[y, j].mean() + (~guess[~y, j]).mean())
            for j, y in ((j, present[:, label]) for j, label in enumerate(common))
            if y.any() and not y.all()
        ]
        scores[name] = (room_acc, float(np.mean(balanced)))
    return scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--houses", type=int, default=6)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--dim", type=int, default=256)
    parser.add_argument("--views", type=int, default=1200, help="views sampled per training house")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = DataRoot(make_world(Path(tmp) / "world", houses=args.houses, seed=args.seed, feature_dim=args.dim))
        rng = np.random.default_rng(0)
        train_all = sample_views(root, root.split_scans("train"), args.views, rng)
        order = rng.permutation(len(train_all[0]))
        half = len(order) // 2
        train = tuple(part[order[:half]] for part in train_all)
        seen = tuple(part[order[half:]] for part in train_all)
        unseen = sample_views(root, root.split_scans("val") + root.split_scans("test"), args.views // 2, rng)
        manifest_path = root.features_dir / SYNTHETIC_DIR / MANIFEST
        manifest = json.loads(manifest_path.read_text())
        flat = {k: v for k, v in manifest.items() if k != "appearance"}
        results = {}
        for label, content in (("no appearance", flat), ("appearance", manifest)):
            manifest_path.write_text(json.dumps(content))
            results[label] = probe(open_feature_store(root), train, {"seen": seen, "unseen": unseen})
    print(f"{args.houses} houses, seed {args.seed}, D = {args.dim}; appearance {manifest['appearance']}")
    print(
        f"{'features':14s} {'room seen':>10s} {'unseen':>7s} {'ratio':>6s} {'object seen':>12s} {'unseen':>7s} {'ratio':>6s}"
    )
    for label, scores in results.items():
        (rs, os_), (ru, ou) = scores["seen"], scores["unseen"]
        print(f"{label:14s} {rs:10.3f} {ru:7.3f} {ru / rs:6.3f} {os_:12.3f} {ou:7.3f} {ou / os_:6.3f}")


if __name__ == "__main__":
    main()
