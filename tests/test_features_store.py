"""Feature stores: the synthetic store of a generated world and a real-format ResNet TSV, one interface."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
import pytest
from world_helpers import small_world

from vnla_tools.camera import TAN_HALF_HFOV, TAN_HALF_VFOV, VIEW_RANGE_M, view_axes
from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import load_graphs
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.features import RealFeatureStore, SyntheticFeatureStore, open_feature_store
from vnla_tools.io.house import read_house
from vnla_tools.io.labels import object_table


def _batch(root: DataRoot, size: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    graphs = load_graphs(root)
    scans = np.array(sorted(graphs))[rng.integers(0, len(graphs), size)]
    vps = np.array([rng.integers(0, graphs[s].num_viewpoints) for s in scans])
    return scans, vps, rng.integers(0, 36, size)


def test_synthetic_store_shapes_dims_and_determinism() -> None:
    root = DataRoot(small_world())
    store = open_feature_store(root)
    assert isinstance(store, SyntheticFeatureStore) and store.dim == 256
    scans, vps, views = _batch(root, 50)
    a = store.features(scans, vps, views)
    assert a.shape == (50, 256) and a.dtype == np.float32 and np.isfinite(a).all()
    assert np.array_equal(a, open_feature_store(root).features(list(scans), vps, views))
    # a batch is the same as its rows one by one
    one = np.concatenate([store.features(scans[i : i + 1], vps[i : i + 1], views[i : i + 1]) for i in range(5)])
    assert np.allclose(one, a[:5], atol=1e-5)
    wide = open_feature_store(root, dim=2048).features(scans, vps, views)
    assert wide.shape == (50, 2048)
    # different views of one viewpoint give different features
    assert not np.allclose(store.features(scans[:1], vps[:1], [0]), store.features(scans[:1], vps[:1], [6]))


def test_synthetic_store_errors() -> None:
    root = DataRoot(small_world())
    store = open_feature_store(root)
    scan = root.scans()[0]
    with pytest.raises(DataError, match="unknown scan"):
        store.features(["nope"], [0], [0])
    with pytest.raises(DataError, match="out of range"):
        store.features([scan], [10_000], [0])
    with pytest.raises(DataError, match="outside 0..35"):
        store.features([scan], [0], [36])
    with pytest.raises(DataError, match="lengths differ"):
        store.features([scan, scan], [0], [0])
    assert store.features([], np.zeros(0, int), np.zeros(0, int)).shape == (0, 256)


def test_labels_in_view_match_house_objects_geometry() -> None:
    """Recompute from the .house file: an object label is in view iff some instance passes the camera test."""
    root = DataRoot(small_world())
    store = open_feature_store(root)
    scan = root.scans()[0]
    house = read_house(root.house_file(scan))
    graph = load_graphs(root, [scan])[scan]
    cat_to_label = {c: i for i, c in enumerate(object_table()["category_mapping_index"])}
    obj_label = np.array(
        [cat_to_label[house.categories["category_mapping_index"][c]] for c in house.objects["category"]]
    )
    centres = house.objects[["cx", "cy", "cz"]].to_numpy()
    obj_region = house.objects["region"].to_numpy()
    pano_region = house.panoramas["region"].to_numpy()
    forward, right, up = view_axes()
    n = graph.num_viewpoints
    vps = np.repeat(np.arange(n), 36)
    views = np.tile(np.arange(36), n)
    seen = store.labels_in_view([scan] * len(vps), vps, views)
    assert seen.shape == (len(vps), 289) and seen.dtype == bool and seen.any()
    for v in range(0, n, max(1, n // 15)):
        d = centres - graph.positions[v]
        same_room = obj_region == pano_region[v]
        for k in (0, 5, 13, 20, 30):
            depth, x, y = d @ forward[k], d @ right[k], d @ up[k]
            inside = (depth > 0.1) & (np.abs(x) <= depth * TAN_HALF_HFOV) & (np.abs(y) <= depth * TAN_HALF_VFOV)
            inside &= np.linalg.norm(d, axis=1) <= VIEW_RANGE_M
            row = seen[v * 36 + k]
            # everything in the same room and in the frustum is seen ...
            assert row[obj_label[inside & same_room]].all()
            # ... and nothing seen lies outside the frustum
            assert set(np.flatnonzero(row)) <= set(obj_label[inside])


def test_views_follow_heading_convention() -> None:
    forward, right, up = view_axes()
    assert np.allclose(forward[12], [0, 1, 0])  # view 12: heading 0 (+y), elevation 0
    assert np.allclose(forward[15], [1, 0, 0], atol=1e-12)  # heading 90 degrees clockwise = +x
    assert forward[0, 2] < 0 and forward[24, 2] > 0  # 0..11 look down, 24..35 look up
    assert np.allclose(up[12], [0, 0, 1])


def _write_tsv(path: Path, rows: list[tuple[str, str, np.ndarray]]) -> None:
    lines = []
    for scan, vp, feats in rows:
        blob = base64.b64encode(feats.astype("<f4").tobytes()).decode("ascii")
        lines.append("\t".join([scan, vp, "640", "480", "60", blob]))
    path.write_text("\n".join(lines) + "\n")


def _real_root(tmp_path: Path) -> tuple[DataRoot, dict]:
    root = DataRoot(tmp_path / "real")
    (root.path / "connectivity").mkdir(parents=True)
    rng = np.random.default_rng(0)
    expected = {}
    rows = []
    for scan, ids in (("scanAAAAAAA", ["a" * 32, "b" * 32, "c" * 32]), ("scanBBBBBBB", ["d" * 32])):
        items = [
            {
                "image_id": i,
                "pose": [1, 0, 0, k, 0, 1, 0, 0, 0, 0, 1, 1.5, 0, 0, 0, 1],
                "included": True,
                "visible": [True] * len(ids),
                "unobstructed": [j != k for j in range(len(ids))],
                "height": 1.5,
            }
            for k, i in enumerate(ids)
        ]
        root.connectivity_file(scan).write_text(json.dumps(items))
        for k, vp in enumerate(ids):
            feats = rng.standard_normal((36, 2048)).astype(np.float32)
            expected[(scan, k)] = feats
            rows.append((scan, vp, feats))
    root.features_dir.mkdir()
    # the TSV lists viewpoints in an order unrelated to the connectivity files
    _write_tsv(root.features_dir / "ResNet-152-imagenet.tsv", rows[::-1])
    return root, expected


def test_real_tsv_store_reads_rows_through_same_interface(tmp_path: Path) -> None:
    root, expected = _real_root(tmp_path)
    store = open_feature_store(root)
    assert isinstance(store, RealFeatureStore) and store.dim == 2048
    scans = np.array(["scanAAAAAAA", "scanBBBBBBB", "scanAAAAAAA", "scanAAAAAAA"])
    vps = np.array([2, 0, 0, 2])
    views = np.array([35, 0, 17, 3])
    got = store.features(scans, vps, views)
    assert got.dtype == np.float32 and got.shape == (4, 2048)
    for b in range(4):
        assert np.array_equal(got[b], expected[(scans[b], vps[b])][views[b]])
    cache = root.features_dir / "ResNet-152-imagenet.npy"
    assert cache.exists()
    stamp = cache.stat().st_mtime_ns
    again = open_feature_store(root, dim=2048).features(scans, vps, views)
    assert np.array_equal(again, got) and cache.stat().st_mtime_ns == stamp  # converted once, reused
    with pytest.raises(DataError, match="2048"):
        open_feature_store(root, dim=512)
    with pytest.raises(DataError, match="labels_in_view"):
        store.labels_in_view(scans, vps, views)
    with pytest.raises(DataError, match="out of range"):
        store.features(["scanBBBBBBB"], [1], [0])


def test_real_tsv_bad_rows_are_located(tmp_path: Path) -> None:
    root, _ = _real_root(tmp_path)
    tsv = root.features_dir / "ResNet-152-imagenet.tsv"
    lines = tsv.read_text().splitlines()
    short = base64.b64encode(np.zeros(10, "<f4").tobytes()).decode()
    lines[1] = "\t".join(lines[1].split("\t")[:5] + [short])
    tsv.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError) as err:
        open_feature_store(root)
    assert err.value.line == 2 and err.value.field == "features"
    assert not (root.features_dir / "ResNet-152-imagenet.npy").exists()


def test_no_features_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no image features"):
        open_feature_store(DataRoot(tmp_path))


def test_synthetic_manifest_problems_are_located(tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "w"
    shutil.copytree(small_world(), copy)
    manifest = copy / "img_features" / "synthetic" / "manifest.json"
    data = json.loads(manifest.read_text())
    del data["noise_bank"]
    manifest.write_text(json.dumps(data))
    with pytest.raises(DataError) as err:
        open_feature_store(DataRoot(copy))
    assert err.value.field == "noise_bank" and err.value.path == str(manifest)
    manifest.write_text("{")
    with pytest.raises(DataError, match="invalid JSON"):
        open_feature_store(DataRoot(copy))
