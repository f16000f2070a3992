"""Every metric of spec/metrics.md on hand-made episode tables (line corridor, 1 m between viewpoints)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_metrics_support import episode, line_graph, table, vps

from vnla_tools.errors import DataError
from vnla_tools.metrics import (
    check_trajectory_edges,
    jsonable,
    per_episode,
    summarize,
    summarize_seeds,
)

G = line_graph(12)
ROOMS = {f"v{i}": ("b" if i < 3 else "k") for i in range(12)}
REGIONS = {f"v{i}": (1 if i < 3 else 7 if i < 5 else 8) for i in range(12)}


def asknav_table():
    a = episode(G, vps(0, 1, 2, 3), [vps(5)], task_id="a", rooms=ROOMS, regions=REGIONS)
    b = episode(G, vps(0, 1, 1, 2, 3, 4, 3, 2, 1), [vps(5)], task_id="b", rooms=ROOMS, regions=REGIONS)
    return table([a, b])


def test_original_metrics_code_definitions() -> None:
    m = summarize(asknav_table())
    assert m["task_type"] == "asknav" and m["radius"] == 2.0 and m["comparison"] == "<="
    assert m["success_rate"] == 0.5  # a stops at 2.0 m (inclusive), b at 4 m
    assert m["oracle_rate"] == 1.0  # b passed v4 at 1 m
    assert m["room_success_rate"] == 0.5  # a stops in a kitchen (k), b in a bathroom (b)
    assert m["nav_error"] == pytest.approx(3.0)
    assert m["oracle_error"] == pytest.approx(1.5)
    assert m["length"] == pytest.approx((3 + 7) / 2)  # walked; turns add 0
    assert m["steps"] == pytest.approx((3 + 8) / 2)
    assert m["spl"] == pytest.approx(0.5)  # a: 5 / max(3, 5) = 1, b failed
    assert m["progress"] == pytest.approx(0.5) and m["ppl"] == pytest.approx(0.5)


def test_original_metrics_options() -> None:
    strict = summarize(asknav_table(), radius=2.0, comparison="<")
    assert strict["comparison"] == "<" and strict["success_rate"] == 0.0 and strict["oracle_rate"] == 0.5
    r2r = summarize(asknav_table(), radius=3.0, comparison="<")
    assert r2r["radius"] == 3.0 and r2r["success_rate"] == 0.5
    prose = summarize(asknav_table(), room_match="region", length="start_to_stop")
    assert prose["room_success_rate"] == 0.0  # v3 is region 7, the goal v5 region 8
    assert prose["length"] == pytest.approx((3 + 1) / 2)
    assert prose["room_match"] == "region" and prose["length_mode"] == "start_to_stop"


def test_noroom_has_no_room_success() -> None:
    rows = [episode(G, vps(0, 1, 2, 3), [vps(5)], task_type="noroom")]
    m = summarize(table(rows))
    assert "room_success_rate" not in m and m["success_rate"] == 1.0


def test_asknav_goals_in_mixed_rooms_rejected() -> None:
    rows = [episode(G, vps(0, 1), [vps(2, 3)], rooms=ROOMS, task_id="mixed")]
    with pytest.raises(DataError, match="mixed.*share one room label"):
        summarize(table(rows))


MP_ROOMS = {f"v{i}": ("a" if i < 4 else "l" if i < 8 else "k") for i in range(12)}


def explicit_rows(task_type: str = "explicit"):
    goals = [vps(1), vps(11)]
    trajs = {
        "both": vps(6, 5, 4, 3, 4, 5, 6, 7, 8, 9),
        "fssf": vps(6, 5, 4, 3, 3),
        "ffss": vps(6, 7, 8, 9),
        "bf": vps(6, 7),
    }
    return [episode(G, t, goals, task_id=k, task_type=task_type, rooms=MP_ROOMS) for k, t in trajs.items()]


def test_explicit_metrics() -> None:
    m = summarize(table(explicit_rows()))
    assert m["task_type"] == "explicit"
    assert m["both_succeed_rate"] == m["task_success_rate"] == 0.25
    assert m["first_success_rate"] == 0.5 and m["second_success_rate"] == 0.5
    for cell in ("first_succeed_second_fail_rate", "first_fail_second_succeed_rate", "both_fail_rate"):
        assert m[cell] == 0.25
    assert m["first_room_success_rate"] == 0.5  # p* = v3 (room a) for both/fssf, v6 (room l) otherwise
    assert m["second_room_success_rate"] == 0.5
    assert m["first_nav_error"] == pytest.approx(3.5)
    assert m["second_nav_error"] == pytest.approx(4.0)
    assert m["oracle_error"] == pytest.approx(3.25) and m["oracle_rate"] == 0.5
    assert m["steps"] == pytest.approx((9 + 4 + 3 + 1) / 4)
    assert m["length"] == pytest.approx((9 + 3 + 3 + 1) / 4)
    assert m["both_succeed_steps"] == 9
    assert m["spl"] == pytest.approx(0.25)  # reference 15 m, walked 9 m
    assert m["progress"] == pytest.approx((1 + 0.5 + 0 + 0) / 4)
    assert m["ppl"] == pytest.approx((1 + 0.5 * 5 / 5) / 4)  # fssf: d(start, G1) = 5, walked 3 to v3


def test_noroom_mp_omits_room_rates() -> None:
    m = summarize(table(explicit_rows("noroom_mp")))
    assert m["task_type"] == "noroom_mp" and "first_room_success_rate" not in m
    assert m["both_succeed_rate"] == 0.25


def test_explicit_sanity_relations() -> None:
    m = summarize(table(explicit_rows()))
    assert m["task_success_rate"] + m["first_succeed_second_fail_rate"] == m["first_success_rate"]
    assert m["task_success_rate"] + m["first_fail_second_succeed_rate"] == m["second_success_rate"]
    cells = ("task_success_rate", "first_succeed_second_fail_rate", "first_fail_second_succeed_rate", "both_fail_rate")
    assert sum(m[c] for c in cells) == pytest.approx(1.0)


def test_ordered_option_and_first_room_at_closest_point() -> None:
    # near G2 (v4) from the start, passes G1 (v1) at v3 (t=3) while staying within 2 m of G2
    row = episode(G, vps(6, 5, 4, 3), [vps(1), vps(4)], task_type="explicit", rooms=MP_ROOMS)
    code = per_episode(table([row]))
    assert bool(code.loc[0, "task_success"]) and code.loc[0, "progress"] == 0.5
    strict = per_episode(table([row]), ordered=True)
    assert not bool(strict.loc[0, "task_success"])
    assert summarize(table([row]), ordered=True)["ordered"] is True


def test_no_success_gives_nan_not_crash() -> None:
    rows = [r for r in explicit_rows() if r["task_id"] in ("ffss", "bf")]
    m = summarize(table(rows))
    assert m["both_succeed_rate"] == 0.0 and math.isnan(m["both_succeed_steps"])
    assert jsonable(m)["both_succeed_steps"] is None


def implicit_rows():
    goals = [vps(4), vps(10)]
    kw = dict(task_type="implicit", short_path_length=10, long_path_length=16, rooms=MP_ROOMS)
    return [
        episode(G, vps(6, 5, 4, 5, 6, 7, 8, 9, 10), goals, task_id="correct", **kw),
        episode(G, vps(6, 7, 8, 9, 10, 9, 8, 7, 6, 5, 4), goals, task_id="wrong", **kw),
        episode(G, vps(6, 7), goals, task_id="fail", **kw),
    ]


def test_implicit_metrics() -> None:
    m = summarize(table(implicit_rows()), radius=0.5)
    assert m["task_type"] == "implicit"
    assert m["correct_order_success_rate"] == m["both_succeed_rate"] == pytest.approx(1 / 3)
    assert m["wrong_order_success_rate"] == pytest.approx(1 / 3)
    assert m["correct_and_wrong_order_success_rate"] == pytest.approx(2 / 3)
    assert m["first_success_rate"] == pytest.approx(2 / 3)  # "wrong" also passes the near goal
    assert m["second_success_rate"] == pytest.approx(1 / 3)
    assert m["correct_order_actual_steps"] == 8
    assert m["correct_order_longer_steps"] == 15  # long_path_length - 1
    assert m["correct_order_expected_steps"] == pytest.approx(0.5 * 9 + 0.5 * 15)
    assert m["successful_step_savings"] == pytest.approx(7)
    assert m["wrong_order_actual_steps"] == 10
    assert m["wrong_order_expected_steps"] == pytest.approx(12)
    assert m["wrong_order_shorter_steps"] == 9
    assert m["wrong_first_nav_error"] == pytest.approx((6 + 0 + 3) / 3)
    assert m["wrong_second_nav_error"] == pytest.approx((0 + 0 + 3) / 3)
    assert m["correct_and_wrong_order_success_rate"] <= 1


def test_implicit_needs_teacher_path_lengths() -> None:
    row = episode(G, vps(6, 5), [vps(4), vps(10)], task_type="implicit", task_id="nolen")
    with pytest.raises(DataError, match="nolen"):
        summarize(table([row]))


def test_three_subtasks_progress_and_ppl() -> None:
    goals = [vps(4), vps(8), vps(2)]
    partial = episode(G, vps(6, 5, 4, 5, 6, 7, 8, 7, 6), goals, task_id="p", task_type="explicit")
    full = episode(G, vps(6, 5, 4, 5, 6, 7, 8, 7, 6, 5, 4, 3, 2), goals, task_id="f", task_type="explicit")
    frame = table([partial, full])
    no_graph = per_episode(frame, radius=0.5)
    assert list(no_graph["progress"]) == pytest.approx([2 / 3, 1.0])
    assert math.isnan(no_graph.loc[0, "ppl"]) and no_graph.loc[1, "ppl"] == pytest.approx(1.0)
    with_graph = per_episode(frame, radius=0.5, graphs={"line": G})
    assert with_graph.loc[0, "ppl"] == pytest.approx(2 / 3 * 6 / 6)
    assert list(with_graph["task_success"]) == [False, True]
    m = summarize(frame, radius=0.5, graphs={"line": G})
    assert m["n_subtasks"] == 3 and m["progress"] == pytest.approx(5 / 6)


def test_mixed_file_scores_original_items_separately() -> None:
    rows = explicit_rows() + [episode(G, vps(0, 1, 2, 3), [vps(5)], task_id="o", rooms=ROOMS)]
    m = summarize(table(rows))
    assert m["num"] == 4 and m["both_succeed_rate"] == 0.25
    assert m["original_num"] == 1 and m["original_success_rate"] == 1.0
    assert m["original_nav_errors"] == 2.0 and m["original_trajectory_steps"] == 3
    assert m["original_room_success_rate"] == 1.0 and m["original_trajectory_lengths"] == 3


def test_mixing_multi_priority_types_rejected() -> None:
    rows = explicit_rows() + implicit_rows()
    with pytest.raises(DataError, match="mixes task types"):
        summarize(table(rows))


def test_bad_options_rejected() -> None:
    with pytest.raises(DataError, match="comparison"):
        summarize(asknav_table(), comparison="==")
    with pytest.raises(DataError, match="radius"):
        summarize(asknav_table(), radius=-1)


def test_malformed_row_names_task_and_field() -> None:
    row = episode(G, vps(0, 1, 2), [vps(5)], task_id="broken", rooms=ROOMS)
    row["step_lengths"] = [1.0]
    with pytest.raises(DataError, match="broken") as err:
        summarize(table([row]))
    assert err.value.field == "step_lengths"


def dtw_reference(cost: np.ndarray) -> float:
    t, k = cost.shape
    d = np.full((t + 1, k + 1), np.inf)
    d[0, 0] = 0
    for i in range(1, t + 1):
        for j in range(1, k + 1):
            d[i, j] = cost[i - 1, j - 1] + min(d[i - 1, j], d[i, j - 1], d[i - 1, j - 1])
    return float(d[t, k])


def test_ndtw_values() -> None:
    frame = asknav_table()
    scored = per_episode(frame)
    # a: v0..v3 against v0..v5 -> DTW 0+0+0+0+1+2 = 3; nDTW = exp(-3 / (6 * 2))
    assert scored.loc[0, "ndtw"] == pytest.approx(math.exp(-3 / 12))
    assert scored.loc[0, "sdtw"] == pytest.approx(math.exp(-3 / 12))
    assert scored.loc[1, "sdtw"] == 0.0  # failed
    exact = episode(G, vps(0, 1, 2, 3, 4, 5), [vps(5)], rooms=ROOMS)
    assert per_episode(table([exact])).loc[0, "ndtw"] == pytest.approx(1.0)


walks = st.lists(st.sampled_from([-1, 0, 1]), min_size=0, max_size=30)


def walk(start: int, moves: list[int]) -> list[str]:
    path = [start]
    for m in moves:
        path.append(min(11, max(0, path[-1] + m)))
    return vps(*path)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 11), walks, st.integers(0, 11), st.integers(0, 11)), min_size=1, max_size=12))
def test_sanity_relations_and_dtw_on_random_walks(cases) -> None:
    rows = [
        episode(G, walk(s, moves), [vps(g1), vps(g2)], task_id=f"r{k}", task_type="explicit", rooms=MP_ROOMS)
        for k, (s, moves, g1, g2) in enumerate(cases)
    ]
    frame = table(rows)
    m = summarize(frame)
    assert m["task_success_rate"] + m["first_succeed_second_fail_rate"] == pytest.approx(m["first_success_rate"])
    assert m["task_success_rate"] + m["first_fail_second_succeed_rate"] == pytest.approx(m["second_success_rate"])
    cells = ("task_success_rate", "first_succeed_second_fail_rate", "first_fail_second_succeed_rate", "both_fail_rate")
    assert sum(m[c] for c in cells) == pytest.approx(1.0)
    assert m["oracle_error"] <= m["second_nav_error"] + 1e-12
    scored = per_episode(frame)
    assert (scored["progress"] >= 0).all() and (scored["ppl"] <= scored["progress"] + 1e-12).all()
    assert (scored["spl"] <= 1 + 1e-12).all() and (scored["ndtw"] <= 1).all() and (scored["ndtw"] > 0).all()
    ordered = per_episode(frame, ordered=True)
    assert (ordered["task_success"] <= scored["task_success"]).all()
    assert (ordered["task_success"] == (scored["progress"] == 1)).all()
    for k, row in enumerate(rows):
        traj = row["trajectory"]
        keep = [0] + [t for t in range(1, len(traj)) if traj[t] != traj[t - 1]]
        cost = np.array(row["reference_dists"])[keep]
        expected = math.exp(-dtw_reference(cost) / (len(row["reference_path"]) * 2.0))
        assert scored.loc[k, "ndtw"] == pytest.approx(expected)


def test_summarize_seeds_mean_std_sem() -> None:
    good = episode(G, vps(0, 1, 2, 3), [vps(5)], rooms=ROOMS, seed=1)
    bad = episode(G, vps(0, 1), [vps(5)], rooms=ROOMS, seed=2)
    also_good = episode(G, vps(0, 1, 2, 3), [vps(5)], rooms=ROOMS, seed=3)
    out = summarize_seeds(table([good, bad, also_good]))
    assert out["seeds"] == [1, 2, 3] and out["task_type"] == "asknav"
    assert out["per_seed"]["2"]["success_rate"] == 0.0
    assert out["mean"]["success_rate"] == pytest.approx(2 / 3)
    std = float(np.std([1, 0, 1], ddof=1))
    assert out["std"]["success_rate"] == pytest.approx(std)
    assert out["sem195"]["success_rate"] == pytest.approx(1.95 * std / math.sqrt(3))
    assert out["radius"] == 2.0 and out["comparison"] == "<="
    single = summarize_seeds(table([good]))
    assert math.isnan(single["std"]["success_rate"])


def test_check_trajectory_edges() -> None:
    graphs = {"line": G}
    check_trajectory_edges(table([episode(G, vps(0, 0, 1, 2, 1), [vps(5)])]), graphs)
    jump = episode(G, vps(0, 1, 3), [vps(5)], task_id="jumper")
    jump["step_lengths"] = [1.0, 2.0]
    with pytest.raises(DataError, match="jumper.*step 1 v1 -> v3 is not an edge") as err:
        check_trajectory_edges(table([jump]), graphs)
    assert err.value.field == "trajectory"
    with pytest.raises(DataError, match="unknown scan"):
        check_trajectory_edges(table([episode(G, vps(0, 1), [vps(5)])]), {})
    ghost = episode(G, vps(0, 1), [vps(5)], task_id="ghost")
    ghost["trajectory"] = ["v0", "nowhere"]
    with pytest.raises(DataError, match="nowhere"):
        check_trajectory_edges(table([ghost]), graphs)


def implicit_three_rows():
    goals = [vps(4), vps(8), vps(1)]  # stored (best) order 4, 8, 1
    kw = dict(task_type="implicit", short_path_length=20, long_path_length=30, rooms=MP_ROOMS)
    return [
        episode(G, vps(6, 5, 4, 5, 6, 7, 8, 7, 6, 5, 4, 3, 2, 1), goals, task_id="correct", **kw),
        episode(G, vps(6, 7, 8, 7, 6, 5, 4, 3, 2, 1, 2, 3, 4), goals, task_id="wrong", **kw),
        episode(G, vps(6, 7, 8, 7, 6, 5, 4), goals, task_id="partial", **kw),
    ]


def test_implicit_three_subtask_metrics() -> None:
    m = summarize(table(implicit_three_rows()), radius=0.5)
    assert m["task_type"] == "implicit" and m["n_subtasks"] == 3
    assert m["correct_order_success_rate"] == pytest.approx(1 / 3)  # stops at the stored last goal, others passed
    assert m["wrong_order_success_rate"] == pytest.approx(1 / 3)  # every goal reached, stops at another one
    assert m["correct_and_wrong_order_success_rate"] == pytest.approx(2 / 3)
    assert m["correct_order_longer_steps"] == 28  # long_path_length - (3 - 1)
    assert m["successful_step_savings"] == pytest.approx(28 - 13)
    assert m["correct_order_expected_steps"] == pytest.approx(0.5 * 18 + 0.5 * 28)
    assert m["wrong_order_actual_steps"] == 12 and m["wrong_order_shorter_steps"] == 18
    # w1: stop to the nearest non-final goal; w2: the final goal's oracle error
    assert m["wrong_first_nav_error"] == pytest.approx((3 + 0 + 0) / 3)
    assert m["wrong_second_nav_error"] == pytest.approx((0 + 0 + 3) / 3)


def test_any_order_completion_steps() -> None:
    from vnla_tools.metrics import any_order_completion_steps

    hit = np.array([[0, 1, 0, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]], dtype=bool)
    assert any_order_completion_steps(hit) == [1, 3, 4]
    assert any_order_completion_steps(hit[[2, 0, 1]]) == [4, 1, 3]  # another order, same steps
    passed = hit.copy()
    passed[2] = [0, 0, 1, 0, 0]  # every goal reached, the stop at none: the last reached is not completed
    assert any_order_completion_steps(passed) == [1, -1, 2]
    back = passed.copy()
    back[0, 4] = True  # ...unless the agent stops at a goal again
    assert any_order_completion_steps(back) == [4, 3, 2]
    assert any_order_completion_steps(np.zeros((3, 4), dtype=bool)) == [-1, -1, -1]
