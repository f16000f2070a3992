"""Task JSON: schemas, format detection, located errors, transformed form, checks against real graphs."""

from __future__ import annotations

import copy
import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import load_graphs
from vnla_tools.io.tasks import (
    check_tasks,
    detect_task_format,
    graph_problems,
    load_schema,
    read_tasks,
    transform_original,
    write_tasks,
)

SCAN = "17DRP5sb8fy"


@pytest.fixture(scope="module")
def graphs(real_root):
    return load_graphs(real_root, [SCAN])


def far_pair(graph, hops: int = 3) -> tuple[str, str, str]:
    """Three viewpoints a, b, c with paths of >= ``hops`` nodes between a-b and b-c."""
    import numpy as np

    nodes = np.nonzero(graph.is_node)[0]
    a = int(nodes[0])
    for b in nodes:
        if len(graph.path_indices(a, int(b))) >= hops:
            for c in nodes:
                if len(graph.path_indices(int(b), int(c))) >= hops:
                    return graph.ids[a], graph.ids[int(b)], graph.ids[int(c)]
    raise AssertionError("no such viewpoints")


def original_item(graph) -> dict:
    a, b, _ = far_pair(graph)
    path = graph.shortest_path(a, b)
    return {
        "scan": SCAN,
        "path_id": 7,
        "paths": [path],
        "distances": [graph.distance(a, b)],
        "heading": 0.5236,
        "instructions": ["find an armchair in the living room ."],
        "object_name": "armchair",
        "object_indices": [3, 4],
        "end_regions": [2],
        "end_region_name": "living room",
        "start_region": 0,
        "start_region_name": "kitchen",
        "trajectories": [[[1, 0, 0], [0, 1, 0], [0, 0, 0]]],
    }


def mp_item(graph, implicit: bool = False) -> dict:
    a, b, c = far_pair(graph)
    path = graph.shortest_path(a, b) + graph.shortest_path(b, c)[1:]
    item = {
        "scan": SCAN,
        "instr_id": 1,
        "instruction": "first find a bed in the bedroom . then find a sink in the bathroom .",
        "start_viewpoint": a,
        "initial_heading": 0.0,
        "start_region": 0,
        "start_region_name": "kitchen",
        "first_goal_viewpoints": [b],
        "second_goal_viewpoints": [c],
        "first_end_regions": [1],
        "first_end_region_name": "bedroom",
        "second_end_region": [2],
        "second_end_region_name": "bathroom",
        "first_object_name": "bed",
        "second_object_name": "sink",
        "first_object_indices": [1],
        "second_object_indices": [5, 6],
        "paths": [path],
        "trajectories": [[[1, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0]]],
    }
    if implicit:
        item.update(short_path_length=4, long_path_length=9)
    return item


def mp_n_item(graph) -> dict:
    a, b, c = far_pair(graph)
    path = graph.shortest_path(a, b) + graph.shortest_path(b, c)[1:] + graph.shortest_path(c, a)[1:]
    return {
        "scan": SCAN,
        "instr_id": 2,
        "instruction": "first find a bed . then find a sink . then find a tv .",
        "start_viewpoint": a,
        "initial_heading": 0.0,
        "start_region": 0,
        "start_region_name": "kitchen",
        "num_subtasks": 3,
        "goal_viewpoints_per_subtask": [[b], [c], [a]],
        "end_regions_per_subtask": [[1], [2], [0]],
        "end_region_name_per_subtask": ["bedroom", "bathroom", "kitchen"],
        "object_name_per_subtask": ["bed", "sink", "tv"],
        "object_indices_per_subtask": [[1], [2], [3]],
        "instruction_per_subtask": ["find a bed .", "find a sink .", "find a tv ."],
        "source_path_ids": [1, 2, 3],
        "paths": [path],
        "trajectories": [[[1, 0, 0], [0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 0, 0]]],
    }


def test_n_subtask_items(graphs):
    item = mp_n_item(graphs[SCAN])
    assert detect_task_format([item]) == "multipriority_n"
    check_tasks([item], graphs)
    off_path = next(
        vp for vp, node in zip(graphs[SCAN].ids, graphs[SCAN].is_node) if node and vp not in item["paths"][0]
    )
    bad = copy.deepcopy(item)
    bad["goal_viewpoints_per_subtask"][1] = [off_path]
    assert graph_problems([bad], graphs, "multipriority_n")[0].field == "paths[0]"
    bad = copy.deepcopy(item)
    bad["object_name_per_subtask"].pop()
    assert graph_problems([bad], graphs, "multipriority_n")[0].field == "object_name_per_subtask"
    bad = copy.deepcopy(item)
    bad["trajectories"][0].pop(1)
    assert graph_problems([bad], graphs, "multipriority_n")[0].field == "trajectories[0]"


def test_schemas_are_valid_draft7():
    import jsonschema

    for kind in ("original", "transformed", "multipriority", "multipriority_n"):
        jsonschema.Draft7Validator.check_schema(load_schema(kind))
    with pytest.raises(DataError):
        load_schema("nonsense")


def test_read_write_round_trip_and_detection(tmp_path, graphs):
    graph = graphs[SCAN]
    for items, kind in (
        ([original_item(graph)], "original"),
        ([mp_item(graph), mp_item(graph, True)], "multipriority"),
        ([transform_original(original_item(graph))], "transformed"),
    ):
        path = tmp_path / f"{kind}.json"
        write_tasks(path, items)
        assert detect_task_format(items) == kind
        assert read_tasks(path) == items
        assert read_tasks(path, kind=kind) == items
        text = path.read_text()
        assert text == json.dumps(items, indent=4, sort_keys=True) + "\n"
        check_tasks(items, graphs)


def test_distances_optional_object_indices_free(tmp_path, graphs):
    item = original_item(graphs[SCAN])
    del item["distances"]
    item["object_indices"] = []
    path = tmp_path / "t.json"
    path.write_text(json.dumps([item, item]))
    assert len(read_tasks(path)) == 2


@pytest.mark.parametrize("key", ["paths", "scan", "trajectories", "end_regions", "heading"])
def test_missing_key_names_task_and_key(tmp_path, graphs, key):
    items = [original_item(graphs[SCAN]) for _ in range(20)]
    del items[17][key]
    path = tmp_path / "t.json"
    path.write_text(json.dumps(items))
    with pytest.raises(DataError) as err:
        read_tasks(path)
    assert f"task 17: missing key '{key}'" in str(err.value)
    assert err.value.field == key and err.value.path == str(path)


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda t: t["paths"][0].__setitem__(1, 5), "paths[0][1]"),
        (lambda t: t.__setitem__("heading", "north"), "heading"),
        (lambda t: t["trajectories"][0].__setitem__(0, [1, 0]), "trajectories[0][0]"),
        (lambda t: t.__setitem__("object_indices", [[1, 2]]), "object_indices[0]"),
        (lambda t: t.__setitem__("path_id", True), "path_id"),
    ],
)
def test_wrong_types_are_located(tmp_path, graphs, change, field):
    items = [original_item(graphs[SCAN]) for _ in range(3)]
    change(items[2])
    path = tmp_path / "t.json"
    path.write_text(json.dumps(items))
    with pytest.raises(DataError) as err:
        read_tasks(path)
    assert err.value.field == field and "task 2:" in str(err.value)


def test_implicit_lengths_come_in_pairs(tmp_path, graphs):
    item = mp_item(graphs[SCAN], implicit=True)
    del item["long_path_length"]
    path = tmp_path / "t.json"
    path.write_text(json.dumps([item]))
    with pytest.raises(DataError):
        read_tasks(path)
    with pytest.raises(DataError):
        write_tasks(tmp_path / "w.json", [item])
    assert not (tmp_path / "w.json").exists()


def test_bad_json_and_not_a_list(tmp_path):
    path = tmp_path / "t.json"
    path.write_text('[\n{"scan": 1,\n')
    with pytest.raises(DataError) as err:
        read_tasks(path)
    assert err.value.line is not None
    path.write_text('{"scan": "x"}')
    with pytest.raises(DataError):
        read_tasks(path)
    path.write_text('[{"foo": 1}]')
    with pytest.raises(DataError) as err:
        read_tasks(path)
    assert err.value.path == str(path)
    with pytest.raises(DataError):
        read_tasks(tmp_path / "missing.json")


def test_transform_original(graphs):
    item = original_item(graphs[SCAN])
    out = transform_original(item)
    assert out["instr_id"] == 7 and out["initial_heading"] == item["heading"]
    assert out["instruction"] == item["instructions"][0]
    assert out["start_viewpoint"] == item["paths"][0][0]
    assert out["goal_viewpoints"] == [item["paths"][0][-1]]
    assert not {"heading", "instructions", "path_id"} & set(out)
    assert out["trajectories"] == item["trajectories"]


def test_graph_checks(graphs):
    graph = graphs[SCAN]
    good = original_item(graph)
    cases = []
    bad = copy.deepcopy(good)
    bad["scan"] = "nope"
    cases.append((bad, "scan", "unknown scan"))
    bad = copy.deepcopy(good)
    bad["paths"][0][1] = "f" * 32
    cases.append((bad, "paths[0][1]", "unknown viewpoint"))
    bad = copy.deepcopy(good)
    del bad["paths"][0][1]
    cases.append((bad, "paths[0][1]", "not an edge"))
    bad = copy.deepcopy(good)
    bad["trajectories"][0].pop()
    cases.append((bad, "trajectories[0]", "stop"))
    bad = copy.deepcopy(good)
    bad["object_name"] = "spaceship"
    cases.append((bad, "object_name", "accepted"))
    for item, field, words in cases:
        problems = graph_problems([good, item], graphs, "original")
        assert len(problems) == 1 and problems[0].index == 1 and problems[0].field == field, problems
        assert words in problems[0].message
        with pytest.raises(DataError) as err:
            check_tasks([good, item], graphs)
        assert err.value.field == field
    mp = mp_item(graph)
    bad = copy.deepcopy(mp)
    bad["trajectories"][0] = [[0, 0, 0]]
    assert graph_problems([bad], graphs, "multipriority")[0].field == "trajectories[0]"
    bad = copy.deepcopy(mp)
    bad["second_goal_viewpoints"] = [mp["first_goal_viewpoints"][0]]
    assert graph_problems([bad], graphs, "multipriority")[0].field == "paths[0]"


JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-5, 5)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=3),
    lambda children: st.lists(children, max_size=3) | st.dictionaries(st.text(max_size=3), children, max_size=3),
    max_leaves=8,
)


def _mutate(value, data):
    """Replace one randomly chosen node of a JSON value (or delete a key) and return the new value."""
    if isinstance(value, dict) and value and data.draw(st.booleans()):
        key = data.draw(st.sampled_from(sorted(value)))
        action = data.draw(st.sampled_from(["delete", "replace", "descend"]))
        if action == "delete":
            del value[key]
        elif action == "replace":
            value[key] = data.draw(JSON_VALUES)
        else:
            value[key] = _mutate(value[key], data)
        return value
    if isinstance(value, list) and value and data.draw(st.booleans()):
        k = data.draw(st.integers(0, len(value) - 1))
        value[k] = _mutate(value[k], data)
        return value
    return data.draw(JSON_VALUES)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), kind=st.sampled_from(["original", "transformed", "multipriority", "multipriority_n"]))
def test_fast_checker_agrees_with_jsonschema(graphs, data, kind):
    import jsonschema

    from vnla_tools.io.tasks import _item_schema, item_is_valid

    graph = graphs[SCAN]
    base = {
        "original": original_item,
        "transformed": lambda g: transform_original(original_item(g)),
        "multipriority": lambda g: mp_item(g, implicit=True),
        "multipriority_n": mp_n_item,
    }[kind](graph)
    item = _mutate(copy.deepcopy(base), data)
    schema = _item_schema(kind)
    assert item_is_valid(kind, item) == jsonschema.Draft7Validator(schema).is_valid(item)
