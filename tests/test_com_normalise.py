"""COM array maths: counting as a matrix product and both normalisations, against hand-worked values."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vnla_tools.com.counting import Incidence, cooccurrence_counts, room_object_counts, rooms_as_items
from vnla_tools.com.normalise import normalise, pmi_logistic, row_wise
from vnla_tools.errors import DataError


def incidence(rows: list[set[int]], rooms: list[int], houses: list[int], n_types: int) -> Incidence:
    objects = np.zeros((len(rows), n_types), dtype=bool)
    for k, types in enumerate(rows):
        objects[k, sorted(types)] = True
    return Incidence(objects, np.array(rooms, dtype=np.int64), np.array(houses, dtype=np.int64))


def test_pmi_negative_value_is_logistic_by_default_and_zero_under_eq_3_2() -> None:
    counts = np.array([[4, 1, 3], [1, 4, 3], [3, 3, 4]])
    # P = 2 * (1 + 3 + 3) = 14, T = 12.
    # (0,1): ln((1/14) / (4/12)^2) = ln(9/14) < 0 -> 1 / (1 + 14/9) = 9/23
    # (0,2): ln((3/14) / (4/12)^2) = ln(27/14) > 0 -> 1 / (1 + 14/27) = 27/41
    s = pmi_logistic(counts)
    assert s[0, 1] == pytest.approx(9 / 23, abs=1e-12)
    assert s[0, 2] == pytest.approx(27 / 41, abs=1e-12)
    assert np.array_equal(np.diag(s), np.ones(3))
    z = pmi_logistic(counts, zero_negative=True)
    assert z[0, 1] == 0.0 and z[1, 0] == 0.0
    assert z[0, 2] == pytest.approx(27 / 41, abs=1e-12)


def test_pmi_zero_count_stays_zero_and_unseen_type_gets_only_its_diagonal() -> None:
    counts = np.array([[2, 0, 1, 0], [0, 3, 2, 0], [1, 2, 3, 0], [0, 0, 0, 0]])
    s = pmi_logistic(counts)
    assert s[0, 1] == 0.0 and s[1, 0] == 0.0
    assert np.array_equal(s[3], [0, 0, 0, 1]) and np.array_equal(s[:, 3], [0, 0, 0, 1])
    # P = 2 * (1 + 2) = 6, T = 8: (0,2) = ln((1/6) / ((2/8)(3/8))) = ln(32/18) -> 1/(1 + 18/32)
    assert s[0, 2] == pytest.approx(32 / 50, abs=1e-12)


def test_row_wise_excludes_diagonal_from_denominator_and_zero_rows_stay_zero() -> None:
    counts = np.array([[5, 1, 3], [1, 2, 1], [0, 0, 0]])
    r = row_wise(counts)
    assert r[0].tolist() == pytest.approx([1.0, 1 / 4, 3 / 4])
    assert r[1].tolist() == pytest.approx([1 / 2, 1.0, 1 / 2])
    assert r[2].tolist() == [0.0, 0.0, 1.0]


def test_unknown_normalisation_is_a_data_error() -> None:
    with pytest.raises(DataError, match="unknown normalisation"):
        normalise(np.eye(2), "softmax")


def test_counts_are_once_per_region_including_the_diagonal() -> None:
    inc = incidence([{0, 1}, {1, 2}, {0}, {0, 1}, {2}], rooms=[0, 1, 0, 0, 1], houses=[0, 0, 0, 1, 1], n_types=4)
    c = cooccurrence_counts(inc)
    assert c.dtype == np.int64
    assert c.tolist() == [[3, 2, 0, 0], [2, 3, 1, 0], [0, 1, 2, 0], [0, 0, 0, 0]]
    assert room_object_counts(inc, n_rooms=3).tolist() == [[3, 2, 0, 0], [0, 1, 2, 0], [0, 0, 0, 0]]
    # once per house: room 0 holds type 0 in both houses (twice in house 0)
    assert room_object_counts(inc, n_rooms=3, per="houses").tolist() == [[2, 2, 0, 0], [0, 1, 2, 0], [0, 0, 0, 0]]


def test_rooms_as_items_block_layout() -> None:
    counts = np.array([[3, 2], [2, 3]])
    ro = np.array([[3, 2], [0, 1], [0, 0]])
    m = rooms_as_items(counts, ro)
    assert m.tolist() == [
        [3, 2, 3, 0, 0],
        [2, 3, 2, 1, 0],
        [3, 2, 5, 0, 0],
        [0, 1, 0, 1, 0],
        [0, 0, 0, 0, 0],
    ]


def loop_counts(rows: list[set[int]], n: int) -> list[list[int]]:
    table = [[0] * n for _ in range(n)]
    for types in rows:
        for i, j in itertools.product(types, types):
            table[i][j] += 1
    return table


def loop_pmi(c: list[list[int]]) -> list[list[float]]:
    n = len(c)
    t = sum(c[i][i] for i in range(n))
    p = sum(c[i][j] for i in range(n) for j in range(n) if i != j)
    out = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(n):
            if i == j:
                out[i][j] = 1.0
            elif c[i][j]:
                v = math.log(c[i][j] / p) - math.log(c[i][i] / t) - math.log(c[j][j] / t)
                out[i][j] = 1 / (1 + math.exp(-v))
    return out


@settings(max_examples=40, deadline=None)
@given(st.lists(st.sets(st.integers(0, 7), max_size=6), max_size=25))
def test_matrix_product_and_pmi_match_a_direct_loop(rows: list[set[int]]) -> None:
    inc = incidence(rows, rooms=[0] * len(rows), houses=[0] * len(rows), n_types=8)
    c = cooccurrence_counts(inc)
    assert c.tolist() == loop_counts(rows, 8)
    s = pmi_logistic(c)
    assert np.allclose(s, loop_pmi(c.tolist()), atol=1e-12)
    assert np.array_equal(s, s.T)
    assert s.min() >= 0.0 and s.max() <= 1.0
