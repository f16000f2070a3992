"""COM-WS: GloVe 6B 50d from the installed package, offline; label similarities and normalisation."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from gensim.models import KeyedVectors

import cli
from vnla_tools.com import build_com, load_com
from vnla_tools.com.outputs import ComPaths
from vnla_tools.com.wordvectors import load_glove, load_text_glove, similarity_matrix
from vnla_tools.errors import DataError
from vnla_tools.io.labels import accepted_objects, com_room_words

LABELS = accepted_objects() + com_room_words()


@pytest.fixture(scope="module")
def glove() -> KeyedVectors:
    return load_glove()


@pytest.fixture(scope="module")
def raw(glove: KeyedVectors) -> np.ndarray:
    matrix, labels, counts = build_com([], "ws", "pmi", vectors=glove, ws_normalisation="none")
    assert labels == LABELS and np.array_equal(matrix, counts)
    return matrix


def at(matrix: np.ndarray, a: str, b: str) -> float:
    return float(matrix[accepted_objects().index(a), accepted_objects().index(b)])


def test_package_vectors_are_glove_6b_50d(glove: KeyedVectors) -> None:
    assert len(glove) == 400_000 and glove.vector_size == 50
    assert glove["the"][:3].tolist() == pytest.approx([0.418, 0.24968, -0.41242])


def test_related_household_pairs_score_higher_than_unrelated(raw: np.ndarray) -> None:
    assert at(raw, "bed", "pillow") > at(raw, "bed", "oven")
    assert at(raw, "toilet", "bathtub") > at(raw, "toilet", "oven")
    assert at(raw, "sink", "faucet") > at(raw, "sink", "piano")


def test_toilet_sink_below_toilet_oven_as_the_spec_reports(raw: np.ndarray) -> None:
    # docs/reference/com.md §6: COM-WS's weakness, toilet-oven (0.547) > toilet-sink (0.495).
    assert at(raw, "toilet", "oven") == pytest.approx(0.547, abs=5e-4)
    assert at(raw, "toilet", "sink") == pytest.approx(0.495, abs=5e-4)


def test_raw_matrix_matches_gensim_multiword_similarity(glove: KeyedVectors, raw: np.ndarray) -> None:
    assert raw.shape == (320, 320)
    assert np.array_equal(raw, raw.T)
    assert np.allclose(np.diag(raw), 1.0, atol=1e-6)
    i, j = LABELS.index("air conditioner"), LABELS.index("dining room")
    assert raw[i, j] == pytest.approx(glove.n_similarity(["air", "conditioner"], ["dining", "room"]), abs=1e-6)
    assert raw[LABELS.index("toilet"), 289 + 18] == pytest.approx(1.0, abs=1e-6)  # object vs room "toilet"
    assert 0.05 < float((raw < 0).mean()) < 0.07  # ~6 % negative (docs/reference/com.md §5)


def test_default_normalisation_clips_then_pmi(glove: KeyedVectors, raw: np.ndarray) -> None:
    m, _, counts = build_com([], "ws", "pmi", vectors=glove)
    assert np.array_equal(counts, raw)
    assert m[raw < 0].max() == 0.0
    assert np.array_equal(np.diag(m), np.ones(320)) and m.min() >= 0.0 and m.max() <= 1.0
    # diagonal similarities are ~1, so PMI keeps the order of the raw similarities
    assert at(m, "bed", "pillow") > at(m, "bed", "oven")
    objects_only, labels, _ = build_com([], "ws", "row", vectors=glove, ws_rooms=False)
    assert objects_only.shape == (289, 289) and labels == accepted_objects()


def write_glove_text(path: Path, glove: KeyedVectors, words: list[str]) -> None:
    path.write_text("".join(f"{w} {' '.join(repr(float(x)) for x in glove[w])}\n" for w in words))


def test_text_glove_file_gives_the_same_matrix(tmp_path: Path, glove: KeyedVectors, raw: np.ndarray) -> None:
    words = sorted({w for label in LABELS for w in label.split(" ")})
    path = tmp_path / "glove.txt"
    write_glove_text(path, glove, words)
    from_text, _, _ = build_com([], "ws", "pmi", vectors=load_text_glove(path), ws_normalisation="none")
    assert np.allclose(from_text, raw, atol=1e-6)


def test_missing_word_names_the_label(tmp_path: Path, glove: KeyedVectors) -> None:
    path = tmp_path / "glove.txt"
    write_glove_text(path, glove, ["air", "altar"])
    with pytest.raises(DataError, match="label 'armchair'"):
        similarity_matrix(load_text_glove(path), ["air", "altar", "armchair"])


def test_malformed_glove_text_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "glove.txt"
    path.write_text("a 1 2 3\nb 1 2\n")
    with pytest.raises(DataError, match=r"glove.txt:2.*expected 3 vector components"):
        load_text_glove(path)


def test_cli_ws_raw_offline(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys, raw: np.ndarray) -> None:
    root = tmp_path / "root"
    root.mkdir()
    monkeypatch.setattr(
        sys, "argv", ["vnla", "build-com", "--data", str(root), "--variant", "ws", "--ws-normalisation", "none"]
    )
    cli.main()
    assert "ws/none 320x320 from GloVe vectors" in capsys.readouterr().out
    paths = ComPaths(root / "com" / "ws_raw")
    assert np.array_equal(np.load(paths.npy), raw)
    tensor, labels = load_com(paths.pt)
    assert labels == LABELS and tensor.shape == (320, 320)
