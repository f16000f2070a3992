"""Original AskNav / NoRoom generation (issue 4) on hand-built houses over real navigation graphs."""

from __future__ import annotations

import json
import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import load_graphs, parse_connectivity
from vnla_tools.io.dataroot import TASK_SPLITS, DataRoot
from vnla_tools.io.house import House, read_house, write_house
from vnla_tools.io.labels import object_table
from vnla_tools.io.tasks import check_tasks, read_tasks
from vnla_tools.nav.sim import BatchSimulator
from vnla_tools.nav.teacher import teacher_trajectory
from vnla_tools.tasks.goals import house_layout, house_targets
from vnla_tools.tasks.original import (
    SPLIT_ROLE,
    generate_original_tasks,
    kind_files,
    parse_sizes,
    path_edges,
    teacher_rollouts,
    vnla_tasks_per_house,
)
from vnla_tools.tasks.templates import asknav_instruction, noroom_instruction
from vnla_tools.world.make import make_world


def _scans(root: DataRoot) -> dict[str, list[str]]:
    return {role: root.split_scans(role) for role in ("train", "val", "test")}


SCANS = {
    "train": ["GdvgFV5R1Z5", "Pm6F8kyY3z2", "HxpKQynjfin", "17DRP5sb8fy"],
    "val": ["8194nk5LbLH"],
    "test": ["2t7WUuJeko7"],
}
SIZES = {"train": 30, "val_seen": 4, "test_seen": 4, "val_unseen": 25, "test_unseen": 20}
LETTERS = ["k", "l", "b", "b", "a", "h", "d", "o", "z"]  # 'b' twice: "one of the bedrooms" happens
LABELS = ["armchair", "books", "chair", "painting", "umbrella", "bed", "lamp", "toilet"]


def _build_house(scan: str, graph, rng: np.random.Generator) -> House:
    """Regions = 4 m grid cells of the viewpoints; 3 objects per region near random viewpoints."""
    cell = np.floor(graph.positions[:, :2] / 4.0).astype(int)
    _, region = np.unique(cell, axis=0, return_inverse=True)
    region = region.ravel()
    n_regions = int(region.max()) + 1
    zeros = dict.fromkeys(["px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi"], 0.0)
    table = object_table().set_index("label")
    cats = table.loc[LABELS]
    at = rng.integers(0, len(graph.ids), size=3 * n_regions)
    centres = graph.positions[at] + rng.normal(0.0, 0.5, size=(len(at), 3))
    obj_region = region[at].copy()
    obj_region[0] = -1  # an instance without a region is skipped
    return House(
        name=scan,
        levels=pd.DataFrame({"num_regions": [0], "label": [""], **{k: [v] for k, v in zeros.items()}}),
        regions=pd.DataFrame({"level": 0, "label": rng.choice(LETTERS, size=n_regions), **zeros, "height": 2.5}),
        panoramas=pd.DataFrame(
            {
                "name": graph.ids,
                "region": region,
                "px": graph.positions[:, 0],
                "py": graph.positions[:, 1],
                "pz": graph.positions[:, 2],
            }
        ),
        categories=pd.DataFrame(
            {
                "category_mapping_index": cats["category_mapping_index"].to_numpy(),
                "category_mapping_name": cats["category_mapping_name"].to_numpy(),
                "mpcat40_index": cats["mpcat40_index"].to_numpy(),
                "mpcat40_name": cats["mpcat40_name"].to_numpy(),
            }
        ),
        objects=pd.DataFrame(
            {
                "region": obj_region,
                "category": rng.integers(0, len(LABELS), size=len(at)),
                "cx": centres[:, 0],
                "cy": centres[:, 1],
                "cz": centres[:, 2],
                **dict.fromkeys(["a0x", "a0y", "a0z", "a1x", "a1y", "a1z", "rx", "ry", "rz"], 0.0),
            }
        ),
    )


def _make_root(path: Path, real: Path) -> DataRoot:
    rng = np.random.default_rng(7)
    (path / "connectivity").mkdir(parents=True)
    (path / "splits").mkdir()
    for split, scans in SCANS.items():
        (path / "splits" / f"scenes_{split}.txt").write_text("\n".join(scans) + "\n")
        for scan in scans:
            target = path / "connectivity" / f"{scan}_connectivity.json"
            shutil.copyfile(real / "connectivity" / f"{scan}_connectivity.json", target)
            write_house(DataRoot(path).house_file(scan), _build_house(scan, parse_connectivity(target), rng))
    return DataRoot(path)


@pytest.fixture(scope="session", params=["hand", "world"])
def source(request):
    return request.param


@pytest.fixture(scope="session")
def generated(source, real_root, tmp_path_factory):
    """Two roots with the same inputs (hand-built houses on real graphs, or a 6-house make-world):
    one generated with 2 workers, one with 1 (same seed)."""
    base = tmp_path_factory.mktemp(f"gen_tasks_{source}")
    if source == "hand":
        first = _make_root(base / "a", real_root)
    else:
        first = DataRoot(make_world(base / "a", houses=6, seed=1))
    shutil.copytree(first.path, base / "b")
    second = DataRoot(base / "b")
    result = generate_original_tasks(first, seed=3, tasks_per_house=SIZES, workers=2, progress=False)
    generate_original_tasks(second, seed=3, tasks_per_house=SIZES, workers=1, progress=False)
    return first, second, result


@pytest.fixture(scope="session")
def tasks(generated):
    root = generated[0]
    return {
        (kind, split): read_tasks(root.task_file(kind, split)) for kind in ("asknav", "noroom") for split in TASK_SPLITS
    }


@pytest.fixture(scope="session")
def graphs(generated):
    return load_graphs(generated[0])


@pytest.fixture(scope="session")
def houses(generated, graphs):
    return {scan: read_house(generated[0].house_file(scan)) for scan in graphs}


@pytest.fixture(scope="session")
def layouts(houses, graphs):
    return {scan: house_layout(houses[scan], graphs[scan]) for scan in graphs}


def test_every_file_validates_and_has_every_key(tasks, graphs):
    keys = {
        "scan",
        "path_id",
        "paths",
        "distances",
        "heading",
        "instructions",
        "object_name",
        "object_indices",
        "end_regions",
        "end_region_name",
        "start_region",
        "start_region_name",
        "trajectories",
    }
    for (kind, split), items in tasks.items():
        assert items, (kind, split)
        check_tasks(items, graphs, kind="original")
        for item in items:
            assert set(item) == keys


def test_sizes_follow_the_per_house_quotas(generated, tasks):
    result, scans = generated[2], _scans(generated[0])
    for kind in ("asknav", "noroom"):
        for split in TASK_SPLITS:
            wanted = SIZES[split] * len(scans[SPLIT_ROLE[split]])
            assert result.requested[kind][split] == wanted
            assert len(tasks[kind, split]) == result.counts[kind][split] == wanted


def test_path_ids_unique_per_kind(tasks):
    for kind in ("asknav", "noroom"):
        ids = [item["path_id"] for split in TASK_SPLITS for item in tasks[kind, split]]
        assert len(ids) == len(set(ids))


def test_paths_are_shortest_and_trajectories_reach_their_goals(tasks, graphs):
    sim = BatchSimulator(graphs)
    scans, starts, headings, actions, goals = [], [], [], [], []
    for items in tasks.values():
        for item in items:
            graph = graphs[item["scan"]]
            start = item["paths"][0][0]
            assert math.isclose(item["heading"] / (math.pi / 6), round(item["heading"] / (math.pi / 6)), abs_tol=1e-9)
            for path, distance, trajectory in zip(item["paths"], item["distances"], item["trajectories"]):
                assert path[0] == start
                walked = sum(graph.distance(a, b) for a, b in zip(path, path[1:]))
                assert walked == pytest.approx(graph.distance(start, path[-1]), abs=1e-9)
                assert distance == pytest.approx(walked, abs=1e-9)
                assert trajectory[-1] == [0, 0, 0] and len(trajectory) <= 25
                assert [0, 0, 0] not in trajectory[:-1]
                scans.append(item["scan"])
                starts.append(start)
                headings.append(item["heading"])
                actions.append(trajectory)
                goals.append(path[-1])
    sim.new_episodes(scans, starts, headings)
    width = max(len(a) for a in actions)
    padded = np.zeros((len(actions), width, 3), dtype=np.int64)
    for b, a in enumerate(actions):
        padded[b, : len(a)] = a
    for t in range(width):
        sim.make_actions(padded[:, t])  # [0,0,0] after the stop keeps the agent in place
    assert sim.viewpoint_ids() == goals


def test_start_is_outside_the_goal_regions_and_far_enough(tasks, graphs, layouts):
    edges = {scan: path_edges(graphs[scan]) for scan in graphs}
    for items in tasks.values():
        for item in items:
            layout, graph = layouts[item["scan"]], graphs[item["scan"]]
            start = graph.ix(item["paths"][0][0])
            goals = [graph.ix(p[-1]) for p in item["paths"]]
            assert item["start_region"] == layout.viewpoint_region[start] >= 0
            assert item["start_region_name"] == layout.region_name(item["start_region"])
            assert item["end_regions"] == sorted({int(layout.viewpoint_region[g]) for g in goals})
            assert item["start_region"] not in item["end_regions"]
            assert min(edges[item["scan"]][start, goals]) >= 2


def test_goal_rule_and_instructions(tasks, graphs, houses, layouts, source):
    for scan, graph in graphs.items():
        house, layout = houses[scan], layouts[scan]
        region_of = dict(zip(house.panoramas["name"], house.panoramas["region"]))
        vp_region = np.array([region_of.get(vp, -1) for vp in graph.ids])
        usable = graph.included & graph.is_node
        # Independent check of the goal rule: nearest included viewpoint of the instance's region.
        centres = house.objects[["cx", "cy", "cz"]].to_numpy(float)
        object_region = house.objects["region"].to_numpy()
        for o, g in zip(layout.object_index.tolist(), layout.object_goal.tolist()):
            same = np.flatnonzero(usable & (vp_region == object_region[o]))
            gaps = np.linalg.norm(graph.positions[same] - centres[o], axis=1)
            assert g == same[int(np.argmin(gaps))]
        served = set(layout.object_index.tolist())
        regions_with_viewpoints = set(vp_region[usable].tolist())
        for o, region, category in zip(house.objects["index"], house.objects["region"], house.objects["category"]):
            if region < 0 or category < 0 or region not in regions_with_viewpoints:
                assert o not in served
        if source == "hand":
            assert 0 not in served  # the instance with region -1
        letters = house.regions["label"].tolist()
        for kind in ("asknav", "noroom"):
            for target in house_targets(layout, kind):
                regions = {letters[r] for r in target.end_regions}
                if kind == "asknav":
                    (letter,) = regions
                    assert target.instruction == asknav_instruction(target.object_name, letter, letters.count(letter))
                else:
                    assert target.instruction == noroom_instruction(target.object_name)
    texts = {item["instructions"][0] for items in tasks.values() for item in items}
    if source == "hand":
        assert any(" in one of the bedrooms ." in t for t in texts)
        assert any(t.startswith("find books ") for t in texts)
    assert all(len(item["instructions"]) == 1 for items in tasks.values() for item in items)


def test_noroom_goals_cover_every_instance_of_the_label(tasks, graphs, layouts):
    for item in tasks["noroom", "train"][::7]:
        graph, layout = graphs[item["scan"]], layouts[item["scan"]]
        mine = [i for i, label in enumerate(layout.object_label) if label == item["object_name"]]
        assert item["object_indices"] == sorted(layout.object_index[mine].tolist())
        assert sorted(graph.ix(p[-1]) for p in item["paths"]) == sorted(set(layout.object_goal[mine].tolist()))


def test_seen_and_unseen_splits_use_the_right_houses_and_no_shared_tuples(tasks, generated):
    scans = _scans(generated[0])
    for kind in ("asknav", "noroom"):
        for split in TASK_SPLITS:
            assert {item["scan"] for item in tasks[kind, split]} == set(scans[SPLIT_ROLE[split]])

        def tuples(split):
            return {(item["scan"], item["paths"][0][0], p[-1]) for item in tasks[kind, split] for p in item["paths"]}

        train = tuples("train")
        assert not train & tuples("val_seen")
        assert not train & tuples("test_seen")
        assert not tuples("val_seen") & tuples("test_seen")


def test_same_seed_gives_identical_bytes_for_any_worker_count(generated):
    first, second, _ = generated
    for kind in ("asknav", "noroom"):
        for name, path in kind_files(first, kind).items():
            assert path.read_bytes() == kind_files(second, kind)[name].read_bytes(), name


def test_other_seed_gives_other_tasks(generated, tmp_path):
    root = DataRoot(tmp_path / "c")
    shutil.copytree(generated[0].path, root.path)
    generate_original_tasks(root, seed=4, kinds=["asknav"], tasks_per_house=SIZES, workers=1, progress=False)
    assert root.task_file("asknav", "train").read_bytes() != generated[0].task_file("asknav", "train").read_bytes()


def test_statistics_files_match_the_data(generated, tasks):
    root = generated[0]
    for kind in ("asknav", "noroom"):
        frame = pd.read_csv(kind_files(root, kind)["stats_csv"])
        assert frame["split"].tolist() == list(TASK_SPLITS)
        for _, row in frame.iterrows():
            items = tasks[kind, row["split"]]
            lengths = [len(t) for item in items for t in item["trajectories"]]
            assert row["tasks"] == len(items)
            assert row["mean_trajectory_length"] == pytest.approx(np.mean(lengths), abs=1e-4)
        text = kind_files(root, kind)["stats_md"].read_text()
        assert f"| train | {len(root.split_scans('train'))} |" in text and "Mean trajectory length" in text
        manifest = json.loads(kind_files(root, kind)["manifest"].read_text())
        assert manifest["seed"] == 3 and sorted(manifest["inputs_sha256"]) == sorted(sum(_scans(root).values(), []))


def test_broken_task_files_are_rejected_with_index_and_key(generated, tmp_path):
    items = json.loads(generated[0].task_file("asknav", "val_seen").read_text())
    broken = [dict(item) for item in items]
    del broken[3]["trajectories"]
    path = tmp_path / "asknav_val_seen.json"
    path.write_text(json.dumps(broken, indent=4))
    with pytest.raises(DataError) as error:
        read_tasks(path)
    assert "task 3" in str(error.value) and error.value.field == "trajectories"
    broken = [dict(item) for item in items]
    broken[5]["heading"] = "north"
    path.write_text(json.dumps(broken, indent=4))
    with pytest.raises(DataError) as error:
        read_tasks(path)
    assert "task 5" in str(error.value) and error.value.field == "heading"
    text = generated[0].task_file("asknav", "val_seen").read_text()
    path.write_text(text[: len(text) // 2])
    with pytest.raises(DataError) as error:
        read_tasks(path)
    assert error.value.line is not None


def test_a_failing_house_leaves_no_files(generated, tmp_path):
    root = DataRoot(tmp_path / "d")
    shutil.copytree(generated[0].path, root.path, ignore=shutil.ignore_patterns("asknav", "noroom"))
    house = root.house_file(root.split_scans("test")[0])
    house.write_text(house.read_text().replace("ASCII 1.1", "ASCII 9"))
    with pytest.raises(DataError):
        generate_original_tasks(root, seed=3, tasks_per_house=SIZES, workers=1, progress=False)
    assert not (root.path / "asknav").exists() and not (root.path / "noroom").exists()


def test_sizes_options():
    assert vnla_tasks_per_house(1.0) == {
        "train": 1693,
        "val_seen": 87,
        "val_unseen": 500,
        "test_seen": 88,
        "test_unseen": 313,
    }
    sizes = parse_sizes("train=10, val_unseen=3", scale=1.0)
    assert sizes["train"] == 10 and sizes["val_unseen"] == 3 and sizes["test_seen"] == 88
    for bad in ("trian=3", "train=x", "train"):
        with pytest.raises(DataError):
            parse_sizes(bad)
    with pytest.raises(DataError):
        parse_sizes("train=-1")


def test_cli_gen_tasks(generated, tmp_path):
    from cli import vnla

    root = tmp_path / "e"
    shutil.copytree(generated[0].path, root, ignore=shutil.ignore_patterns("asknav", "noroom"))
    sizes = ",".join(f"{k}={v}" for k, v in SIZES.items())
    result = CliRunner().invoke(
        vnla, ["gen-tasks", "--data", str(root), "--seed", "3", "--kinds", "asknav", "--workers", "1", "--sizes", sizes]
    )
    assert result.exit_code == 0, result.output
    assert (
        "Mean trajectory length" in result.output and f"| test_unseen | 1 | {SIZES['test_unseen']} |" in result.output
    )
    assert (root / "asknav" / "asknav_train.json").read_bytes() == generated[0].task_file(
        "asknav", "train"
    ).read_bytes()
    assert not (root / "noroom").exists()
    result = CliRunner().invoke(vnla, ["gen-tasks", "--data", str(root), "--kinds", "roomless"])
    assert isinstance(result.exception, DataError)


def test_teacher_rollouts_equal_the_teacher(generated, graphs):
    scan = generated[0].split_scans("val")[0]
    graph = graphs[scan]
    rng = np.random.default_rng(0)
    nodes = np.flatnonzero(graph.included & graph.is_node)
    starts, goals = rng.choice(nodes, 40), rng.choice(nodes, 40)
    steps = rng.integers(0, 12, 40)
    for cap in (499, 6):
        actions, lengths = teacher_rollouts(BatchSimulator({scan: graph}), starts, steps, goals, cap)
        for b in range(40):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                expected, _ = teacher_trajectory(
                    graph, graph.ids[starts[b]], steps[b] * math.pi / 6, [graph.ids[goals[b]]], max_actions=cap
                )
            if lengths[b] > 0:
                assert actions[b, : lengths[b]].tolist() == expected
            else:
                assert len(expected) == cap and expected[-1] != [0, 0, 0]
                assert actions[b].tolist() == expected
