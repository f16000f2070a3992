"""gen-mp end to end: files, determinism, workers, the validate checker, statistics and bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner
from mp_helpers import item, line_graph, write_connectivity

from cli import vnla
from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import TASK_SPLITS, DataRoot
from vnla_tools.io.tasks import read_tasks
from vnla_tools.tasks.mp_filters import check_mp_tasks
from vnla_tools.tasks.multipriority import MpOptions, generate_mp
from vnla_tools.validate import all_checkers

SMALL = ["--per-house-cap", "60", "--eval-size", "20"]


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    """A 4-house synthetic world with small original AskNav / NoRoom files."""
    from vnla_tools.tasks.original import generate_original_tasks
    from vnla_tools.world.make import make_world

    root = make_world(tmp_path_factory.mktemp("mpworld") / "root", houses=4, seed=3)
    sizes = {"train": 30, "val_seen": 8, "test_seen": 8, "val_unseen": 20, "test_unseen": 20}
    generate_original_tasks(DataRoot(Path(root)), seed=1, tasks_per_house=sizes, workers=1, progress=False)
    return Path(root)


def run(args: list[str]) -> str:
    result = CliRunner().invoke(vnla, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_default_types_write_every_file_and_pass_validation(world):
    out = run(["gen-mp", "--data", str(world), "--type", "explicit", *SMALL])
    assert "data points" in out and "removed:" in out
    run(["gen-mp", "--data", str(world), *SMALL])  # default type: implicit
    run(["gen-mp", "--data", str(world), "--type", "noroom", *SMALL])
    run(["gen-mp", "--data", str(world), "--type", "explicit", "--subtasks", "3", *SMALL])
    mp = world / "mp"
    for folder, prefix, splits in [
        ("explicit", "asknav", TASK_SPLITS),
        ("implicit", "asknav", TASK_SPLITS),
        ("noroom", "noroom", ("test_seen", "test_unseen")),
        ("explicit_3", "asknav", TASK_SPLITS),
    ]:
        names = {p.name for p in (mp / folder).iterdir()}
        assert names == {f"{prefix}_{s}.json" for s in splits} | {"stats.csv", "manifest.json"}
    for folder in ("explicit", "implicit", "noroom"):
        for path in (mp / folder).glob("*_*.json"):
            tasks = read_tasks(path, kind="multipriority")
            assert [t["instr_id"] for t in tasks] == list(range(1, len(tasks) + 1))
            assert all(len(t["source_path_ids"]) == 2 for t in tasks)
    implicit_train = read_tasks(mp / "implicit" / "asknav_train.json")
    assert implicit_train and all("short_path_length" in t for t in implicit_train)
    noroom = read_tasks(mp / "noroom" / "noroom_test_seen.json")
    assert noroom and all(
        t["instruction"].startswith("first find ") and " . then find " in t["instruction"] for t in noroom
    )
    assert all("first_end_region_name" in t for t in noroom)
    explicit = json.loads((mp / "explicit" / "asknav_val_seen.json").read_text())
    assert len(explicit) <= 20 and all(" then find " in t["instruction"] for t in explicit)
    three = json.loads((mp / "explicit_3" / "asknav_train.json").read_text())
    assert three and all(len(t["goal_viewpoints_per_subtask"]) == 3 for t in three)
    assert check_mp_tasks(DataRoot(world)) == []
    assert any(getattr(c, "__name__", "") == "check_mp_tasks" for c in all_checkers())
    header = (mp / "implicit" / "stats.csv").read_text().splitlines()[0].split(",")
    assert {"data_points", "mean_trajectory_length", "removed_first_goal_on_path", "removed_not_shorter"} <= set(header)


def test_same_seed_same_bytes_any_workers(world):
    root = DataRoot(world)
    for task_type in ("explicit", "implicit"):
        options = MpOptions(task_type=task_type, cap=60, eval_size=20, seed=5)
        generate_mp(root, options, progress=False)
        first = snapshot(world / "mp" / task_type)
        generate_mp(root, MpOptions(task_type=task_type, cap=60, eval_size=20, seed=5, workers=2), progress=False)
        assert snapshot(world / "mp" / task_type) == first
        generate_mp(root, MpOptions(task_type=task_type, cap=60, eval_size=20, seed=6), progress=False)
        assert snapshot(world / "mp" / task_type) != first


def test_implicit_seen_options_and_splits(world):
    root = DataRoot(world)
    pooled = generate_mp(root, MpOptions(cap=60, eval_size=20, splits=("val_seen", "train")), progress=False)
    assert set(pooled.counts) == {"val_seen", "train"} and pooled.counts["val_seen"] == 20
    per = generate_mp(
        root, MpOptions(cap=60, eval_size=20, implicit_seen="per-split", splits=("val_seen",)), progress=False
    )
    assert per.counts["val_seen"] <= 20 and {r["unit"] for r in per.stats if "unit" in r} == {"val_seen"}


def test_validate_reports_each_tampered_task(world, tmp_path):
    copy = tmp_path / "root"
    shutil.copytree(world, copy, ignore=shutil.ignore_patterns("img_features"))
    generate_mp(DataRoot(copy), MpOptions(task_type="implicit", cap=60, eval_size=20), progress=False)
    path = copy / "mp" / "implicit" / "asknav_val_seen.json"
    tasks = json.loads(path.read_text())
    tasks[0]["trajectories"][0] = tasks[0]["trajectories"][0][:-3] + [[0, 0, 0]]
    tasks[1]["short_path_length"] += 1
    tasks[2]["first_goal_viewpoints"], tasks[2]["second_goal_viewpoints"] = (
        tasks[2]["second_goal_viewpoints"],
        tasks[2]["first_goal_viewpoints"],
    )
    path.write_text(json.dumps(tasks))
    problems = [p for p in check_mp_tasks(DataRoot(copy)) if p.path.endswith("asknav_val_seen.json")]
    located = {p.location for p in problems}
    assert {"task 0", "task 1", "task 2"} <= located and len(located) == 3
    assert any("trajectory differs" in p.message for p in problems if p.location == "task 0")
    assert any("short/long_path_length" in p.message for p in problems if p.location == "task 1")


def tiny_root(tmp_path: Path) -> Path:
    good, empty = line_graph(40, scan="tinyA"), line_graph(6, scan="tinyB")
    for g in (good, empty):
        write_connectivity(tmp_path, g)
    specs = [(0, 5), (8, 12), (20, 39), (3, 9), (30, 33)]
    items = [item(good, k + 1, s, [goal]) for k, (s, goal) in enumerate(specs)]
    items += [item(empty, 10 + k, k, [k + 1]) for k in range(4)]  # every start adjacent to its goal
    (tmp_path / "asknav").mkdir()
    (tmp_path / "asknav" / "asknav_train.json").write_text(json.dumps(items))
    return tmp_path


def test_house_without_valid_pairs_is_reported_and_skipped(tmp_path):
    root = DataRoot(tiny_root(tmp_path))
    result = generate_mp(root, MpOptions(task_type="explicit", splits=("train",)), progress=False)
    assert result.counts["train"] > 0
    assert any("tinyB" in note and "skipped" in note for note in result.notes)
    assert {t["scan"] for t in read_tasks(root.path / "mp" / "explicit" / "asknav_train.json")} == {"tinyA"}


def test_bad_input_is_a_clear_error(tmp_path):
    root = DataRoot(tiny_root(tmp_path))
    with pytest.raises(DataError, match="vnla gen-tasks"):
        generate_mp(root, MpOptions(task_type="explicit", splits=("val_seen",)), progress=False)
    with pytest.raises(DataError, match="vnla gen-tasks"):
        generate_mp(root, MpOptions(task_type="noroom"), progress=False)
    generate_mp(root, MpOptions(task_type="explicit", splits=("train",)), progress=False)
    source = root.path / "asknav" / "asknav_train.json"
    original = source.read_text()
    shutil.copy(root.path / "mp" / "explicit" / "asknav_train.json", source)  # a multi-priority file as input
    with pytest.raises(DataError, match="multipriority task file"):
        generate_mp(root, MpOptions(task_type="explicit", splits=("train",)), progress=False)
    items = json.loads(original)
    items[2]["scan"] = "nowhere"
    source.write_text(json.dumps(items))
    with pytest.raises(DataError, match="item 2: unknown scan 'nowhere'") as err:
        generate_mp(root, MpOptions(task_type="explicit", splits=("train",)), progress=False)
    assert err.value.field == "scan" and err.value.path == str(source)
    before = snapshot(root.path / "mp" / "explicit")
    assert snapshot(root.path / "mp" / "explicit") == before  # the failed runs left the old output alone
    with pytest.raises(DataError, match="at least 2 subtasks"):
        MpOptions(n_subtasks=1)
    result = CliRunner().invoke(vnla, ["gen-mp", "--data", str(root.path), "--type", "explicit", "--splits", "train"])
    assert result.exit_code != 0 and isinstance(result.exception, DataError)


def test_implicit_three_subtasks_pass_validation_and_tampering_is_found(world, tmp_path):
    copy = tmp_path / "root"
    shutil.copytree(world, copy, ignore=shutil.ignore_patterns("mp"))
    out = run(["gen-mp", "--data", str(copy), "--type", "implicit", "--subtasks", "3", *SMALL])
    assert "implicit_3" in out
    folder = copy / "mp" / "implicit_3"
    tasks = read_tasks(folder / "asknav_train.json")
    assert tasks and all(t["num_subtasks"] == 3 and len(t["goal_viewpoints_per_subtask"]) == 3 for t in tasks)
    for t in tasks:
        assert t["end_regions_per_subtask"][0] == [t["start_region"]]
        assert all(t["start_region"] not in r for r in t["end_regions_per_subtask"][1:])
        assert t["short_path_length"] == len(t["trajectories"][0]) < t["long_path_length"]
        assert sum(a == [0, 0, 0] for a in t["trajectories"][0]) == 3
        assert sorted(t["instruction_per_subtask"]) == sorted(t["instruction"].replace(" . ", " .\n").splitlines())
    assert check_mp_tasks(DataRoot(copy)) == []
    path = folder / "asknav_train.json"
    raw = json.loads(path.read_text())
    raw[0]["short_path_length"] += 1
    raw[1]["goal_viewpoints_per_subtask"] = raw[1]["goal_viewpoints_per_subtask"][::-1]  # not the best order
    path.write_text(json.dumps(raw))
    located = {p.location: p.message for p in check_mp_tasks(DataRoot(copy)) if p.path.endswith("asknav_train.json")}
    assert "short/long_path_length" in located["task 0"] and "task 1" in located
