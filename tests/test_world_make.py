"""make-world: formats, determinism, graph properties, splits, house read-back, priors."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from world_helpers import small_world

from cli import vnla
from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import load_graphs
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.house import read_house
from vnla_tools.io.labels import accepted_objects, object_table
from vnla_tools.io.panorama_regions import panorama_to_region, read_panorama_to_region
from vnla_tools.world.layout import make_layout
from vnla_tools.world.make import make_world, split_sizes
from vnla_tools.world.objects import add_missing_labels, place_objects
from vnla_tools.world.priors import load_priors


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_make_world_twice_same_bytes_cli(tmp_path: Path) -> None:
    runner = CliRunner()
    for name in ("a", "b"):
        result = runner.invoke(
            vnla, ["make-world", "--out", str(tmp_path / name), "--houses", "2", "--seed", "11", "--feature-dim", "64"]
        )
        assert result.exit_code == 0, result.output
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert a.keys() == b.keys() and a == b
    assert "connectivity/scans.txt" in a and "world_manifest.json" in a


def test_different_seed_differs(tmp_path: Path) -> None:
    a = make_world(tmp_path / "a", houses=1, seed=1)
    b = make_world(tmp_path / "b", houses=1, seed=2)
    assert DataRoot(a).scans() != DataRoot(b).scans()


def test_refuses_non_empty_output_and_leaves_it(tmp_path: Path) -> None:
    out = tmp_path / "w"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    with pytest.raises(DataError, match="not empty"):
        make_world(out, houses=1, seed=0)
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    make_world(out, houses=1, seed=0, overwrite=True)
    assert not (out / "keep.txt").exists() and (out / "world_manifest.json").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging left behind


def test_bad_arguments() -> None:
    with pytest.raises(DataError):
        make_world("/nonexistent-never", houses=0)
    with pytest.raises(DataError):
        make_world("/nonexistent-never", houses=1, feature_dim=0)


def test_split_sizes_follow_vnla() -> None:
    assert split_sizes(90) == {"train": 61, "val": 11, "test": 18}
    assert split_sizes(36) == {"train": 25, "val": 4, "test": 7}
    assert split_sizes(3) == {"train": 1, "val": 1, "test": 1}
    for n in range(1, 120):
        assert sum(split_sizes(n).values()) == n and min(split_sizes(n).values()) >= 0


def test_layout_of_data_root_and_names() -> None:
    root = DataRoot(small_world())
    scans = root.scans()
    assert len(scans) == 6 and all(re.fullmatch(r"[0-9A-Za-z]{11}", s) for s in scans)
    split = [s for name in ("train", "val", "test") for s in root.split_scans(name)]
    assert sorted(split) == sorted(scans)
    for scan in scans:
        assert root.house_file(scan).exists() and root.panorama_to_region_file(scan).exists()


def test_connectivity_json_fields_and_graph_properties() -> None:
    root = DataRoot(small_world())
    graphs = load_graphs(root)
    for scan, graph in graphs.items():
        items = json.loads(root.connectivity_file(scan).read_text())
        n = len(items)
        for item in items:
            assert set(item) == {"image_id", "pose", "included", "visible", "unobstructed", "height"}
            assert re.fullmatch(r"[0-9a-f]{32}", item["image_id"])
            assert len(item["pose"]) == 16 and item["pose"][12:] == [0.0, 0.0, 0.0, 1.0]
            assert len(item["visible"]) == n == len(item["unobstructed"])
            rot = np.array(item["pose"]).reshape(4, 4)[:3, :3]
            assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-5)
        unob = np.array([it["unobstructed"] for it in items])
        vis = np.array([it["visible"] for it in items])
        assert (unob == unob.T).all() and not unob.diagonal().any()
        assert (vis == vis.T).all() and (vis | ~unob).all()
        inc = np.flatnonzero(graph.included)
        assert graph.is_node[inc].all()
        # teacher reachability: finite shortest-path distance between every pair of included viewpoints
        assert np.isfinite(graph.distances[np.ix_(inc, inc)]).all()
        assert graph.edge_lengths.max() < 6.0 and graph.edge_lengths.min() > 0.2


def test_house_read_back_matches_graph_and_mapping() -> None:
    root = DataRoot(small_world())
    accepted = set(object_table()["category_mapping_index"])
    levels_seen = set()
    for scan, graph in load_graphs(root).items():
        house = read_house(root.house_file(scan))
        assert house.name == scan
        assert list(house.panoramas["name"]) == graph.ids
        assert np.allclose(house.panoramas[["px", "py", "pz"]].to_numpy(), graph.positions)
        assert len(house.portals) > 0 and len(house.objects) > 0
        assert set(house.categories["category_mapping_index"]) <= accepted
        assert (house.objects["category"] >= 0).all() and (house.objects["region"] >= 0).all()
        # object centres lie inside their region's box
        reg = house.regions.iloc[house.objects["region"].to_numpy()]
        for axis in "xy":
            c = house.objects[f"c{axis}"].to_numpy()
            assert (c >= reg[f"{axis}lo"].to_numpy() - 1e-6).all() and (c <= reg[f"{axis}hi"].to_numpy() + 1e-6).all()
        mapping = read_panorama_to_region(root.panorama_to_region_file(scan))
        letters = house.regions["label"].to_numpy()
        assert list(mapping["label"]) == list(letters[house.panoramas["region"].to_numpy()])
        assert panorama_to_region(root, scan) == dict(zip(mapping["viewpoint"], mapping["label"]))
        levels = len(house.levels)
        levels_seen.add(levels)
        stairs = house.regions["label"].to_numpy() == "s"
        if levels > 1:
            assert stairs.sum() == levels and set(house.regions["level"][stairs]) == set(range(levels))
            # a path crosses levels: some edge joins viewpoints whose regions are on different levels
            level_of = house.regions["level"].to_numpy()[house.panoramas["region"].to_numpy()]
            e = graph.edges
            assert (level_of[e[:, 0]] != level_of[e[:, 1]]).any()
    assert max(levels_seen) > 1


def test_priors_put_objects_in_plausible_rooms() -> None:
    priors = load_priors()
    labels = priors.labels
    col = priors.letter_index
    assert priors.presence[labels.index("toilet"), col("a")] > 0.5
    assert priors.presence[labels.index("toilet"), col("k")] == 0
    assert priors.presence[labels.index("oven"), col("k")] > 0.5
    assert priors.presence[labels.index("oven"), col("b")] == 0
    sofa = priors.presence[labels.index("sofa")]
    assert sofa[col("l")] > 2 * sofa[col("b")] and sofa[col("f")] > 2 * sofa[col("o")]
    assert (priors.presence.max(axis=1) > 0).all() and len(labels) == 289


def test_every_accepted_label_reachable_in_a_world() -> None:
    priors = load_priors()
    layouts = [make_layout(np.random.default_rng([9, h]), priors) for h in range(12)]
    objects = [place_objects(np.random.default_rng([10, h]), lay, priors) for h, lay in enumerate(layouts)]
    filled = add_missing_labels(np.random.default_rng(0), layouts, objects, priors)
    letters = {x for lay in layouts for x in lay.room_letter}
    reachable = {i for i in range(289) if any(priors.presence[i, priors.letter_index(x)] > 0 for x in letters)}
    present = set(np.concatenate([o.label for o in filled]).tolist())
    assert present == reachable and len(reachable) > 250
    for lay, objs in zip(layouts, filled):
        held = [lay.room_letter[r] for r in objs.region]
        for label, letter in zip(objs.label, held):
            assert priors.presence[label, priors.letter_index(letter)] > 0
    assert accepted_objects()[0] == "air conditioner"


def test_default_world_generated_once_and_reused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    from vnla_tools.world import default

    monkeypatch.setattr(default, "DEFAULT_HOUSES", 2)
    path = default.ensure_default_world(tmp_path)
    assert path == default.default_world_path(tmp_path) and path.name.startswith("default_world_")
    assert "generating the embedded default world" in capsys.readouterr().err
    manifest = (path / "world_manifest.json").read_bytes()
    assert json.loads(manifest)["houses"] == 2
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # nothing half-built left beside it
    again = default.ensure_default_world(tmp_path, announce=False)
    assert again == path and (path / "world_manifest.json").read_bytes() == manifest
    assert capsys.readouterr().err == ""


def test_graph_shape_close_to_matterport_even_for_a_small_world() -> None:
    """Per-edge figures are stable for a few houses (the full 90-house check is benchmarks/world_realism.py)."""
    graphs = load_graphs(small_world()).values()
    degree = np.concatenate([g.adjacency.sum(axis=1)[g.included] for g in graphs]).mean()
    length = np.median(np.concatenate([g.edge_lengths for g in graphs]))
    assert 0.8 <= degree / 4.06 <= 1.25 and 0.8 <= length / 2.06 <= 1.25


def test_resolve_data_root_falls_back_to_default_world(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from vnla_tools.dataroot import resolve_data_root
    from vnla_tools.world import default

    monkeypatch.setattr(default, "DEFAULT_HOUSES", 2)
    for var in ("VNLA_DATA_DIR", "PT_DATA_DIR"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("VNLA_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.chdir(tmp_path)
    root = resolve_data_root(None, announce=False)
    assert root.path == default.default_world_path(tmp_path / "cache")
    assert len(load_graphs(root)) == 2


def test_default_world_comes_with_original_tasks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`vnla gen-mp` / `vnla train` need the original task files; the default world ships them."""
    from vnla_tools.io.dataroot import TASK_SPLITS, DataRoot
    from vnla_tools.world import default

    monkeypatch.setattr(default, "DEFAULT_HOUSES", 6)
    root = DataRoot(default.ensure_default_world(tmp_path, announce=False))
    for kind in ("asknav", "noroom"):
        for split in TASK_SPLITS:
            assert root.task_file(kind, split).exists(), (kind, split)
