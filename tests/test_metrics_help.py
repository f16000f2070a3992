"""Help-request histogram over normalised time and the asking-reason breakdown (docs/reference/metrics.md §4)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_metrics_support import episode, line_graph, table

from vnla_tools.errors import DataError
from vnla_tools.metrics import HISTOGRAM_LABELS, ask_reason_breakdown, help_histogram, reason_group

G = line_graph(12)


def stay(length: int) -> list[str]:
    """A trajectory of ``length`` points (L = steps + 1)."""
    return ["v0"] * length


def ep(length: int, asks, task_id: str = "t"):
    return episode(G, stay(length), [["v5"]], task_id=task_id, task_type="noroom", asks=asks)


def test_bins_are_right_closed_intervals() -> None:
    # L = 10: step i -> t = (i+1)/10 lands exactly on the right edge of bin i
    rows = [ep(10, [(i, "deviate") for i in range(10)])]
    h = help_histogram(table(rows))
    assert (
        h["labels"] == list(HISTOGRAM_LABELS) == ["0.1", "0.2", "0.3", "0.4", "0.5", "0.6", "0.7", "0.8", "0.9", "1.0"]
    )
    assert h["counts"] == [1] * 10
    # L = 20: steps 1 (t=0.1) and 2 (t=0.15) -> bins (0,0.1] and (0.1,0.2]; step 0 (t=0.05) -> (0,0.1]
    h = help_histogram(table([ep(20, [(0, "x"), (1, "x"), (2, "x")])]))
    assert h["counts"][:3] == [2, 1, 0] and sum(h["counts"]) == 3
    # L = 11: t = 1/11 -> bin 0, 2/11 -> bin 1, 11/11 -> bin 9
    h = help_histogram(table([ep(11, [(0, "x"), (1, "x"), (10, "x")])]))
    assert h["counts"][0] == 1 and h["counts"][1] == 1 and h["counts"][9] == 1


def test_series_sums_to_100_and_mean_asks() -> None:
    rows = [ep(10, [(0, "a"), (4, "b")], "a"), ep(25, [(24, "c")], "b"), ep(7, [], "c")]
    h = help_histogram(table(rows))
    assert sum(h["percent"]) == pytest.approx(100.0)
    assert h["n_asks"] == 3 and h["n_episodes"] == 3
    assert h["mean_asks_per_episode"] == pytest.approx(1.0)
    assert h["percent"][0] == pytest.approx(100 / 3) and h["percent"][9] == pytest.approx(100 / 3)


def test_no_requests_gives_nan_shares() -> None:
    h = help_histogram(table([ep(5, [])]))
    assert h["n_asks"] == 0 and all(math.isnan(p) for p in h["percent"])
    assert h["mean_asks_per_episode"] == 0.0


def test_ask_step_outside_trajectory_rejected() -> None:
    with pytest.raises(DataError, match="late") as err:
        help_histogram(table([ep(5, [(5, "x")], "late")]))
    assert err.value.field == "ask_steps"


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.integers(2, 120), st.data()), min_size=1, max_size=8))
def test_exact_bins_match_rational_definition(cases) -> None:
    rows, expected = [], [0] * 10
    for k, (length, data) in enumerate(cases):
        steps = data.draw(st.lists(st.integers(0, length - 1), unique=True, max_size=6))
        rows.append(ep(length, [(s, "deviate") for s in steps], f"e{k}"))
        for s in steps:
            t_num, t_den = s + 1, length  # t = (i+1)/L; bin = smallest b with t <= (b+1)/10
            expected[next(b for b in range(10) if 10 * t_num <= (b + 1) * t_den)] += 1
    h = help_histogram(table(rows))
    assert h["counts"] == expected
    if sum(expected):
        assert sum(h["percent"]) == pytest.approx(100.0)


def test_reason_breakdown() -> None:
    asks = [(0, "deviate"), (1, "uncertain"), (2, "uncertain"), (3, "unmoved"), (4, "why_not"), (9, "arrive")]
    rows = [ep(10, asks, "a"), ep(10, [(5, "pass"), (6, "mystery")], "b")]
    out = ask_reason_breakdown(table(rows))
    assert out["groups"][:5] == ["deviated", "confused", "unmoved", "budget", "at goal, not stopping"]
    assert out["counts"]["confused"] == 2 and out["counts"]["at goal, not stopping"] == 1
    assert out["counts"]["no teacher reason"] == 1 and out["counts"]["other"] == 1
    assert out["n_recorded"] == 8
    assert sum(out["percent"].values()) == pytest.approx(100.0)
    assert out["by_bin"]["confused"][1] == 1 and out["by_bin"]["confused"][2] == 1
    assert out["by_bin"]["at goal, not stopping"][9] == 1
    assert reason_group("exceed") == "no teacher reason"


def test_reasons_must_parallel_ask_steps() -> None:
    row = ep(10, [(0, "deviate"), (1, "deviate")], "mismatch")
    row["ask_reasons"] = ["deviate"]
    with pytest.raises(DataError, match="mismatch"):
        ask_reason_breakdown(table([row]))
