"""The fast task-list text equals json.dumps(indent=4, sort_keys=True), ids numbered while streaming."""

from __future__ import annotations

import io

from hypothesis import given, settings
from hypothesis import strategies as st

from vnla_tools.io.atomic import dumps_json
from vnla_tools.io.task_writer import TaskEncoder, dumps_tasks, item_text, write_task_texts

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 40), st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=6)
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=4), inner, max_size=4)),
    max_leaves=20,
)
triples = st.lists(st.lists(st.integers(-1, 12), min_size=3, max_size=3), max_size=6)
tasks = st.lists(
    st.fixed_dictionaries(
        {
            "scan": st.text(max_size=5),
            "trajectories": st.lists(triples, max_size=3),
            "paths": st.lists(st.lists(st.text(max_size=3), max_size=3), max_size=2),
            "extra": values,
        }
    ),
    max_size=4,
)


@settings(max_examples=150, deadline=None)
@given(values)
def test_any_json_value(value):
    assert dumps_tasks(value) == dumps_json(value)


@settings(max_examples=100, deadline=None)
@given(tasks)
def test_streamed_task_lists_number_instr_id(items):
    encoder = TaskEncoder()
    handle = io.StringIO()
    assert write_task_texts(handle, (item_text(encoder, t) for t in items)) == len(items)
    assert handle.getvalue() == dumps_json([{**t, "instr_id": k + 1} for k, t in enumerate(items)])


def test_trajectories_built_from_shared_legs_encode_like_lists():
    from vnla_tools.io.task_writer import Trajectory

    a, b = [[0, 1, 0], [1, 0, 0], [0, 0, 0]], [[2, 0, 0], [0, 0, 0]]
    items = [
        {"trajectories": [Trajectory([a, b]), Trajectory([b, a])]},
        {"trajectories": [Trajectory([b])], "x": [[1.0, 0, 0]]},
    ]
    assert items[0]["trajectories"][0] == a + b
    assert (
        dumps_tasks(items)
        == dumps_json(items)
        == dumps_json([{"trajectories": [a + b, b + a]}, {"trajectories": [b], "x": [[1.0, 0, 0]]}])
    )
