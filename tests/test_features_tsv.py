"""Streaming TSV -> .npy conversion: exact rows, float16, cache folder, reuse, located errors, atomicity."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from tests.feature_fixtures import fixture_row, graph_keys, write_feature_tsv
from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.feature_tsv import StorePaths, convert_tsv, npy_header, store_paths, tsv_lines
from vnla_tools.io.features import RealFeatureStore, open_feature_store

SCANS = {"scanAAAAAAA": ["a" * 32, "b" * 32, "c" * 32], "scanBBBBBBB": ["d" * 32, "e" * 32]}


def _root(tmp_path: Path, excluded: str | None = None) -> DataRoot:
    root = DataRoot(tmp_path / "real")
    (root.path / "connectivity").mkdir(parents=True)
    for scan, ids in SCANS.items():
        items = [
            {
                "image_id": i,
                "included": i != excluded,
                "pose": [0.0] * 16,
                "height": 1.5,
                "visible": [True] * len(ids),
                "unobstructed": [j != k for j in range(len(ids))],
            }
            for k, i in enumerate(ids)
        ]
        root.connectivity_file(scan).write_text(json.dumps(items))
    return root


def _tsv(root: DataRoot, keys=None) -> Path:
    tsv = root.features_dir / "ResNet-152-imagenet.tsv"
    keys = graph_keys(root.connectivity_dir, sorted(SCANS)) if keys is None else keys
    write_feature_tsv(tsv, keys[::-1], seed=7)  # row order unrelated to the graphs
    return tsv


def _expected(root: DataRoot):
    keys = graph_keys(root.connectivity_dir, sorted(SCANS))[::-1]
    return {key: fixture_row(7, k) for k, key in enumerate(keys)}


def test_conversion_is_exact_and_reused(tmp_path):
    root = _root(tmp_path)
    tsv = _tsv(root)
    expected = _expected(root)
    store = open_feature_store(root)
    assert isinstance(store, RealFeatureStore) and store.paths.npy == tsv.with_suffix(".npy")
    for (scan, vp), rows in expected.items():
        ix = SCANS[scan].index(vp)
        got = store.features([scan] * 36, np.full(36, ix), np.arange(36))
        assert got.dtype == np.float32 and np.array_equal(got, rows)
    assert isinstance(store.matrix, np.memmap) and store.matrix.shape == (5 * 36, 2048)
    stamp = store.paths.npy.stat().st_mtime_ns
    again = open_feature_store(root)
    assert again.paths.npy.stat().st_mtime_ns == stamp  # reused, not converted again
    os.utime(tsv, ns=(stamp, stamp + 10**9))  # the TSV changed: converted again
    open_feature_store(root)
    assert store.paths.npy.stat().st_mtime_ns != stamp


def test_float16_store_in_a_cache_folder_outside_the_root(tmp_path):
    root = _root(tmp_path)
    tsv = _tsv(root)
    cache = tmp_path / "cache"
    half = open_feature_store(DataRoot(root.path, features_cache=cache, features_dtype="float16"))
    full = open_feature_store(DataRoot(root.path, features_cache=cache))
    assert sorted(p.name for p in root.features_dir.iterdir()) == [tsv.name]  # the data root is untouched
    assert half.paths.npy.parent == cache and half.paths.npy.name.endswith(".float16.npy")
    assert half.matrix.dtype == np.float16
    size32, size16 = full.paths.npy.stat().st_size, half.paths.npy.stat().st_size
    assert size16 - 128 == (size32 - 128) // 2
    scans, vps, views = ["scanBBBBBBB"] * 3, np.array([0, 1, 1]), np.array([0, 17, 35])
    a, b = full.features(scans, vps, views), half.features(scans, vps, views)
    assert b.dtype == np.float32 and not np.array_equal(a, b)
    assert np.allclose(a, b, rtol=1e-3, atol=1e-4)  # float16: 11 significant bits
    with pytest.raises(DataError, match="dtype"):
        store_paths(tsv, "float64")


def test_line_endings_blank_lines_and_missing_final_newline(tmp_path):
    tsv = tmp_path / "f.tsv"
    tsv.write_bytes(b"a\tb\r\n\n   \nc\td\n\ne\tf")
    assert [(n, bytes(line)) for n, line in tsv_lines(tsv, block=3)] == [(1, b"a\tb"), (4, b"c\td"), (6, b"e\tf")]
    header = npy_header(12, 4, "float16")
    assert len(header) == 128 and header.endswith(b"\n")


def _convert(tmp_path: Path, lines: list[bytes], dim: int = 2) -> tuple[StorePaths, int]:
    tsv = tmp_path / "x.tsv"
    tsv.write_bytes(b"\n".join(lines) + b"\n")
    paths = StorePaths(tmp_path / "x.npy", tmp_path / "x.keys.txt", tmp_path / "x.cache.json")
    return paths, convert_tsv(tsv, paths, dim=dim)


def _row(scan: bytes, vp: bytes, values: np.ndarray) -> bytes:
    import base64

    return b"\t".join([scan, vp, b"640", b"480", b"60", base64.b64encode(values.astype("<f4").tobytes())])


def test_small_dim_conversion_round_trip(tmp_path):
    rows = [np.arange(72, dtype=np.float32) + k for k in range(3)]
    paths, count = _convert(tmp_path, [_row(b"s", f"v{k}".encode(), r) for k, r in enumerate(rows)])
    assert count == 3
    out = np.load(paths.npy, mmap_mode="r")
    assert out.shape == (108, 2) and np.array_equal(out.reshape(3, 72), np.stack(rows))
    assert paths.keys.read_text().split() == ["s_v0", "s_v1", "s_v2"]


@pytest.mark.parametrize(
    "bad, line, field, message",
    [
        (lambda r: r.replace(b"\t60\t", b"\t"), 2, None, "6 tab-separated fields"),
        (lambda r: r[:-8] + b"!!!!!!!!", 2, "features", "base64"),
        (lambda r: r.replace(b"\t480\t", b"\tabc\t"), 2, "image_h", "not a number"),
        (lambda r: r.rsplit(b"\t", 1)[0] + b"\tAAAAAAAA", 2, "features", "36x2"),
        (lambda r: r.replace(b"s\tv1", b"s\tv0"), 2, "viewpointId", "duplicate row for s_v0 .first on line 1"),
    ],
)
def test_bad_rows_are_located_and_nothing_is_written(tmp_path, bad, line, field, message):
    rows = [_row(b"s", f"v{k}".encode(), np.ones(72)) for k in range(3)]
    rows[1] = bad(rows[1])
    with pytest.raises(DataError, match=message) as err:
        _convert(tmp_path, rows)
    assert err.value.line == line and err.value.field == field
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.tsv"]


def test_keys_are_checked_against_the_graphs(tmp_path):
    root = _root(tmp_path)
    keys = graph_keys(root.connectivity_dir, sorted(SCANS))
    tsv = _tsv(root, keys + [("scanAAAAAAA", "z" * 32)])
    with pytest.raises(DataError, match="viewpoint of no graph") as err:
        open_feature_store(root)
    assert err.value.path == str(tsv) and err.value.line == 1 and err.value.field == "viewpointId"
    _tsv(root, keys + [("scanCCCCCCC", "z" * 32)])
    with pytest.raises(DataError, match="scan 'scanCCCCCCC' has no connectivity file") as err:
        open_feature_store(root)
    assert err.value.field == "scanId"
    _tsv(root, keys[:1] + keys[2:])
    with pytest.raises(DataError, match=f"included viewpoint {'b' * 32} has no row") as err:
        open_feature_store(root)
    assert err.value.path == str(root.connectivity_file("scanAAAAAAA")) and err.value.field == "image_id"
    assert sorted(p.name for p in root.features_dir.iterdir()) == [tsv.name]
    # a viewpoint excluded from navigation needs no row
    excluded = _root(tmp_path / "ex", excluded="b" * 32)
    _tsv(excluded, keys[:1] + keys[2:])
    assert open_feature_store(excluded).matrix.shape == (4 * 36, 2048)
