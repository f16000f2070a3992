"""``vnla info`` / ``vnla validate`` on the real root and on a small root broken one way at a time."""

from __future__ import annotations

import json
import shutil

import pandas as pd
import pytest
from click.testing import CliRunner

import vnla_tools.validate as validate_module
from cli import vnla
from vnla_tools.info import format_summary, summarise
from vnla_tools.io.connectivity import parse_connectivity
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.house import House, write_house
from vnla_tools.io.panorama_regions import write_panorama_to_region
from vnla_tools.io.tasks import write_tasks
from vnla_tools.validate import Problem, validate

TRAIN, TEST = "17DRP5sb8fy", "gZ6f7yhEvPG"


def house_for(graph, scan: str) -> House:
    n = graph.num_viewpoints
    box = {c: [0.0, 1.0] for c in ("px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi")}
    return House(
        scan,
        "",
        (0, 0, 0, 10, 10, 3),
        regions=pd.DataFrame({"level": [-1, -1], "label": ["k", "l"], "height": [2.5, 2.5], **box}),
        panoramas=pd.DataFrame(
            {
                "name": graph.ids,
                "region": [k % 2 for k in range(n)],
                "px": graph.positions[:, 0],
                "py": graph.positions[:, 1],
                "pz": graph.positions[:, 2],
            }
        ),
        categories=pd.DataFrame(
            {
                "category_mapping_index": [34],
                "category_mapping_name": ["armchair"],
                "mpcat40_index": [3],
                "mpcat40_name": ["chair"],
            }
        ),
        objects=pd.DataFrame(
            {"region": [1], "category": [0], **{f"{v}{a}": [0.5] for v in ("c", "a0", "a1", "r") for a in "xyz"}}
        ),
    )


def task_for(graph, scan: str) -> dict:
    import numpy as np

    nodes = np.nonzero(graph.is_node)[0]
    a, b = graph.ids[int(nodes[0])], graph.ids[int(nodes[-1])]
    return {
        "scan": scan,
        "path_id": 1,
        "paths": [graph.shortest_path(a, b)],
        "heading": 0.0,
        "instructions": ["find an armchair in the living room ."],
        "object_name": "armchair",
        "object_indices": [0],
        "end_regions": [1],
        "end_region_name": "living room",
        "start_region": 0,
        "start_region_name": "kitchen",
        "trajectories": [[[1, 0, 0], [0, 0, 0]]],
    }


@pytest.fixture()
def small_root(tmp_path, real_root) -> DataRoot:
    root = DataRoot(tmp_path / "root")
    root.connectivity_dir.mkdir(parents=True)
    for scan in (TRAIN, TEST):
        shutil.copy(real_root / "connectivity" / f"{scan}_connectivity.json", root.connectivity_file(scan))
        graph = parse_connectivity(root.connectivity_file(scan))
        house = house_for(graph, scan)
        write_house(root.house_file(scan), house)
        write_panorama_to_region(root.panorama_to_region_file(scan), house)
    (root.path / "splits").mkdir()
    for split, scans in (("train", [TRAIN]), ("val", []), ("test", [TEST])):
        root.split_file(split).write_text("".join(s + "\n" for s in scans))
    g_train = parse_connectivity(root.connectivity_file(TRAIN))
    g_test = parse_connectivity(root.connectivity_file(TEST))
    write_tasks(root.task_file("asknav", "train"), [task_for(g_train, TRAIN)])
    write_tasks(root.task_file("asknav", "test_unseen"), [task_for(g_test, TEST)])
    return root


def test_real_root_is_valid_and_summarised(real_root):
    root = DataRoot(real_root)
    assert validate(root) == []
    summary = summarise(root)
    rows = summary.scans.set_index("split")
    assert rows.loc["all", "scans"] == 90 and rows.loc["all", "included"] == 10567
    assert rows.loc["train", "scans"] == 61 and rows.loc["val", "scans"] == 11 and rows.loc["test", "scans"] == 18
    assert "regions by room label" in format_summary(summary)


def test_small_root_is_valid_and_summarised(small_root):
    assert validate(small_root) == []
    summary = summarise(small_root)
    assert summary.houses.loc[0, "house files"] == 2 and summary.houses.loc[0, "objects of accepted labels"] == 2
    assert summary.rooms.set_index("letter").loc["k", "regions"] == 2
    assert summary.tasks["file"].tolist() == ["asknav/asknav_test_unseen.json", "asknav/asknav_train.json"]
    assert set(summary.tasks["format"]) == {"original"}


def only(problems: list[Problem]) -> Problem:
    assert len(problems) == 1, problems
    return problems[0]


def test_broken_house_line(small_root):
    path = small_root.house_file(TRAIN)
    lines = path.read_text().splitlines()
    lines[2] = lines[2].replace(" k ", " k x ", 1)
    path.write_text("\n".join(lines) + "\n")
    problem = only(validate(small_root, [validate_module.check_houses]))
    assert problem.path.endswith(f"{TRAIN}.house") and problem.location.startswith("line 3")


def test_mapping_disagrees_with_house(small_root):
    path = small_root.panorama_to_region_file(TEST)
    lines = path.read_text().splitlines()
    first = lines[0].split()
    lines[0] = " ".join(first[:3] + ["b"])
    path.write_text("\n".join(lines) + "\n")
    assert "disagrees with the .house" in only(validate(small_root)).message


def test_house_missing_panoramas(small_root):
    graph = parse_connectivity(small_root.connectivity_file(TEST))
    house = house_for(graph, TEST)
    included = graph.ids[int(graph.included.argmax())]
    house.panoramas = house.panoramas[house.panoramas["name"] != included].drop(columns="index")
    write_house(small_root.house_file(TEST), house)
    small_root.panorama_to_region_file(TEST).unlink()
    problem = only(validate(small_root, [validate_module.check_houses]))
    assert "no panorama line" in problem.message and included in problem.message


def test_split_problems(small_root):
    small_root.split_file("val").write_text(TRAIN + "\nnoSuchScan\n")
    messages = sorted(p.message for p in validate(small_root, [validate_module.check_splits]))
    assert messages == [f"scan {TRAIN} is also in train", "unknown scan 'noSuchScan'"]
    small_root.split_file("val").unlink()
    assert only(validate(small_root, [validate_module.check_splits])).message == "split file not found"


def test_task_problems(small_root):
    path = small_root.task_file("asknav", "train")
    items = json.loads(path.read_text())
    del items[0]["paths"]
    path.write_text(json.dumps(items))
    problem = only(validate(small_root))
    assert problem.path == "asknav/asknav_train.json"
    assert problem.location == "task 0, field 'paths'" and problem.message == "missing key 'paths'"


def test_unseen_tasks_must_use_test_houses(small_root):
    graph = parse_connectivity(small_root.connectivity_file(TRAIN))
    write_tasks(small_root.task_file("asknav", "test_unseen"), [task_for(graph, TRAIN)])
    assert "not in the test split" in only(validate(small_root)).message


def test_broken_connectivity_is_reported_once_per_checker(small_root):
    small_root.connectivity_file(TEST).write_text("[{")
    problems = validate(small_root, [validate_module.check_connectivity])
    assert only(problems).path.endswith(f"{TEST}_connectivity.json") and "invalid JSON" in problems[0].message


def test_extra_checker_by_name(small_root, monkeypatch):
    monkeypatch.setattr(validate_module, "EXTRA_CHECKERS", [f"{__name__}:always_one_problem"])
    assert only(validate(small_root)).message == "extra checker ran"


def always_one_problem(root: DataRoot) -> list[Problem]:
    return [Problem(str(root.path), "", "extra checker ran")]


def test_cli_info_and_validate(small_root):
    runner = CliRunner()
    result = runner.invoke(vnla, ["info", "--data", str(small_root.path)])
    assert result.exit_code == 0 and "task files" in result.output and "asknav/asknav_train.json" in result.output
    result = runner.invoke(vnla, ["validate", "--data", str(small_root.path)])
    assert result.exit_code == 0 and "no problems" in result.output
    small_root.split_file("val").write_text("noSuchScan\n")
    result = runner.invoke(vnla, ["validate", "--data", str(small_root.path)])
    assert result.exit_code == 1 and "splits/scenes_val.txt: line 1: unknown scan 'noSuchScan'" in result.output
