"""COM from hand-made .house files: counts and normalisations worked out by hand, CLI outputs, errors."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import cli
from vnla_tools.com import build_com, load_com
from vnla_tools.com.outputs import ComPaths
from vnla_tools.errors import DataError
from vnla_tools.io.house import House, write_house
from vnla_tools.io.labels import accepted_objects, com_room_words, region_letters

OBJ = {name: accepted_objects().index(name) for name in ("toilet", "sink", "oven", "bed")}
ROOM = {letter: 289 + region_letters().index(letter) for letter in ("a", "b", "k")}
# House C block: (category_mapping_index, name); "wall" (1) is not an accepted object.
CATEGORIES = [(28, "toilet"), (22, "sink"), (112, "oven"), (1, "wall")]
CAT = {name: k for k, (_, name) in enumerate(CATEGORIES)}


def make_house(name: str, regions: list[str], objects: list[tuple[int, int]]) -> House:
    """A small valid house: one level, ``regions`` letters, ``objects`` as (region, category row)."""
    zeros = lambda n: [0.0] * n  # noqa: E731
    return House(
        name=name,
        label="",
        bbox=(0, 0, 0, 10, 10, 3),
        levels=pd.DataFrame(
            {
                "num_regions": [0],
                "label": [""],
                **{c: [0.0] for c in ("px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi")},
            }
        ),
        regions=pd.DataFrame(
            {
                "level": [0] * len(regions),
                "label": regions,
                **{
                    c: zeros(len(regions))
                    for c in ("px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi", "height")
                },
            }
        ),
        categories=pd.DataFrame(
            {
                "category_mapping_index": [m for m, _ in CATEGORIES],
                "category_mapping_name": [n for _, n in CATEGORIES],
                "mpcat40_index": [1] * len(CATEGORIES),
                "mpcat40_name": ["x"] * len(CATEGORIES),
            }
        ),
        objects=pd.DataFrame(
            {
                "region": [r for r, _ in objects],
                "category": [c for _, c in objects],
                **{f"{v}{a}": zeros(len(objects)) for v in ("c", "a0", "a1", "r") for a in "xyz"},
            }
        ),
    )


T, S, O, W = CAT["toilet"], CAT["sink"], CAT["oven"], CAT["wall"]
# House A: bathroom {toilet, sink, sink, wall}, kitchen {sink, oven}, bathroom {toilet}; one object of
# category -1 (skipped; with wrap it is "wall", still ignored).
HOUSE_A = make_house("houseA", ["a", "k", "a"], [(0, T), (0, S), (0, S), (0, W), (1, S), (1, O), (2, T), (2, -1)])
# House B: bathroom {toilet, sink}, kitchen {oven}; a toilet with region -1 (skipped; wrap -> kitchen).
HOUSE_B = make_house("houseB", ["a", "k"], [(0, T), (0, S), (0, T), (1, O), (-1, T)])
# Region type sets: {T,S} {S,O} {T} | {T,S} {O}
#   C: TT=3 SS=3 OO=2 TS=2 SO=1 TO=0; bed never occurs.  T (diagonal total) = 8, P (off-diagonal) = 6.


def index(name: str) -> int:
    return OBJ[name]


def test_counts_once_per_region_type_level() -> None:
    _, labels, c = build_com([HOUSE_A, HOUSE_B], "com", "pmi")
    assert labels == accepted_objects() and c.shape == (289, 289)
    t, s, o, b = (index(n) for n in ("toilet", "sink", "oven", "bed"))
    sub = c[np.ix_([t, s, o, b], [t, s, o, b])]
    assert sub.tolist() == [[3, 2, 0, 0], [2, 3, 1, 0], [0, 1, 2, 0], [0, 0, 0, 0]]
    assert c.sum() == 3 + 3 + 2 + 2 * (2 + 1)  # nothing else is counted (wall ignored)


def test_pmi_values_by_hand() -> None:
    m, _, _ = build_com([HOUSE_A, HOUSE_B], "com", "pmi")
    t, s, o, b = (index(n) for n in ("toilet", "sink", "oven", "bed"))
    # toilet-sink: (2/6) / ((3/8)(3/8)) = 64/27 -> 1 / (1 + 27/64) = 64/91
    assert m[t, s] == pytest.approx(64 / 91, abs=1e-12) and m[s, t] == m[t, s]
    # sink-oven: (1/6) / ((3/8)(2/8)) = 16/9 -> 16/25
    assert m[s, o] == pytest.approx(16 / 25, abs=1e-12)
    assert m[t, o] == 0.0  # never co-occur
    assert m[b].sum() == 1.0 and m[b, b] == 1.0  # never occurs: only its diagonal
    assert np.array_equal(np.diag(m), np.ones(289))
    assert np.count_nonzero(m) == 289 + 4


def test_row_wise_by_hand() -> None:
    r, _, _ = build_com([HOUSE_A, HOUSE_B], "com", "row")
    t, s, o, b = (index(n) for n in ("toilet", "sink", "oven", "bed"))
    assert r[t, s] == 1.0 and r[t, o] == 0.0  # toilet row: off-diagonal sum 2
    assert r[s, t] == pytest.approx(2 / 3) and r[s, o] == pytest.approx(1 / 3)  # sink row: 3
    assert r[o, s] == 1.0 and r[o, t] == 0.0
    assert r[b].sum() == 1.0  # zero denominator -> 0, diagonal 1


def test_minus_one_wrap_compat_uses_last_region_and_category() -> None:
    _, _, c = build_com([HOUSE_A, HOUSE_B], "com", "pmi", region_minus_one="wrap")
    t, o = index("toilet"), index("oven")
    assert c[t, t] == 4 and c[t, o] == 1 and c[o, t] == 1  # house B's region -1 toilet -> kitchen {oven}


def test_ro_blocks_and_pmi_over_the_whole_matrix() -> None:
    m, labels, c = build_com([HOUSE_A, HOUSE_B], "ro", "pmi")
    assert labels == accepted_objects() + com_room_words() and c.shape == (320, 320)
    t, s, o = index("toilet"), index("sink"), index("oven")
    a, k, b = ROOM["a"], ROOM["k"], ROOM["b"]
    # RO: bathroom {toilet 3, sink 2}, kitchen {sink 1, oven 2}; room diagonal = its incidence total
    assert c[[t, s, o], a].tolist() == [3, 2, 0] and c[a, [t, s, o]].tolist() == [3, 2, 0]
    assert c[[t, s, o], k].tolist() == [0, 1, 2]
    assert c[a, a] == 5 and c[k, k] == 3 and c[a, k] == 0 and c[b].sum() == 0
    # P = 6 + 2 * 8 = 22, T = 8 + 5 + 3 = 16
    # toilet-bathroom: (3/22) / ((3/16)(5/16)) = 128/55 -> 128/183
    assert m[t, a] == pytest.approx(128 / 183, abs=1e-12) and m[a, t] == m[t, a]
    # oven-kitchen: (2/22) / ((2/16)(3/16)) = 128/33 -> 128/161
    assert m[o, k] == pytest.approx(128 / 161, abs=1e-12)
    # toilet-sink changes with the totals: (2/22) / (3/16)^2 = 256/99 -> 256/355
    assert m[t, s] == pytest.approx(256 / 355, abs=1e-12)
    assert m[a, k] == 0.0 and m[b].sum() == 1.0 and m[a, a] == 1.0


def test_ro_per_house_option_and_row_wise() -> None:
    _, _, c = build_com([HOUSE_A, HOUSE_B], "ro", "pmi", ro_count="houses")
    t, a = index("toilet"), ROOM["a"]
    assert c[t, a] == 2 and c[a, a] == 4  # toilet in a bathroom of 2 houses; bathroom total 2 + 2
    r, _, _ = build_com([HOUSE_A, HOUSE_B], "ro", "row")
    s = index("sink")
    assert r[t, s] == pytest.approx(2 / 5) and r[t, a] == pytest.approx(3 / 5)  # 2 (sink) + 3 (bathroom)
    assert r[a, t] == pytest.approx(3 / 5) and r[a, a] == 1.0


def test_object_pointing_at_missing_region_in_memory_is_a_data_error() -> None:
    house = make_house("bad", ["a"], [(0, T)])
    house.objects.loc[0, "region"] = 4
    with pytest.raises(DataError, match="region 4 but the house has 1 regions"):
        build_com([house], "com", "pmi")


# ---------------------------------------------------------------- files and CLI


def make_root(tmp_path: Path, houses: list[House], train: list[str] | None = None) -> Path:
    root = tmp_path / "root"
    for house in houses:
        write_house(root / "v1" / "scans" / house.name / "house_segmentations" / f"{house.name}.house", house)
    (root / "splits").mkdir(parents=True)
    names = [h.name for h in houses] if train is None else train
    (root / "splits" / "scenes_train.txt").write_text("\n".join(names) + "\n")
    (root / "connectivity").mkdir()
    (root / "connectivity" / "scans.txt").write_text("\n".join(names) + "\n")
    return root


def run_cli(monkeypatch: pytest.MonkeyPatch, *args: str) -> int:
    monkeypatch.setattr(sys, "argv", ["vnla", *map(str, args)])
    try:
        cli.main()
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def house_path(root: Path, scan: str) -> Path:
    return root / "v1" / "scans" / scan / "house_segmentations" / f"{scan}.house"


def test_cli_writes_all_outputs_consistently(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    root = make_root(tmp_path, [HOUSE_A, HOUSE_B])
    assert run_cli(monkeypatch, "build-com", "--data", root, "--variant", "ro", "--crop", "250:320,250:320") == 0
    assert "ro/pmi 320x320 from 2 train houses" in capsys.readouterr().out
    paths = ComPaths(root / "com" / "ro_pmi")
    assert all(p.is_file() for p in paths.all())
    matrix = np.load(paths.npy)
    expected, labels, counts = build_com([HOUSE_A, HOUSE_B], "ro", "pmi")
    assert matrix.dtype == np.float64 and np.array_equal(matrix, expected)
    assert paths.labels.read_text().splitlines() == labels
    tensor, loaded_labels = load_com(paths.prefix)
    assert tensor.dtype == torch.float32 and torch.equal(tensor, torch.from_numpy(expected.astype(np.float32)))
    assert loaded_labels == labels
    tidy = pd.read_parquet(paths.parquet)
    assert len(tidy) == 320 * 320
    row = tidy[(tidy.row_index == index("toilet")) & (tidy.column_index == ROOM["a"])].iloc[0]
    assert (row.row_label, row.column_label, row["count"]) == ("toilet", "bathroom", 3)
    assert row.value == pytest.approx(128 / 183)
    manifest = json.loads(paths.manifest.read_text())
    assert manifest["houses"] == ["houseA", "houseB"] and manifest["variant"] == "ro"
    assert manifest["inputs"]["houses"]["houseA"] == hashlib.sha256(house_path(root, "houseA").read_bytes()).hexdigest()
    assert manifest["options"]["zero_negative_pmi"] is False and manifest["crop"] == "250:320,250:320"
    assert paths.png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_load_com_of_a_bare_original_matrix_pt(tmp_path: Path) -> None:
    path = tmp_path / "matrix.pt"
    torch.save(torch.eye(320), path, _use_new_zipfile_serialization=False)
    tensor, labels = load_com(path)
    assert tensor.shape == (320, 320) and labels[289:] == com_room_words()


def outputs_left(root: Path) -> list[Path]:
    com = root / "com"
    return sorted(com.rglob("*")) if com.exists() else []


def corrupt_object_line(path: Path, replace: dict[int, str], nth: int = 0) -> int:
    """Rewrite tokens of the ``nth`` O line; return its 1-based line number."""
    lines = path.read_text().splitlines()
    numbers = [k for k, line in enumerate(lines) if line.startswith("O ")]
    k = numbers[nth]
    tokens = lines[k].split()
    for position, value in replace.items():
        tokens[position] = value
    lines[k] = " ".join(tokens)
    path.write_text("\n".join(lines) + "\n")
    return k + 1


@pytest.mark.parametrize(
    "replace, message",
    [
        ({2: "5"}, "region 5 does not name one of the 3 regions"),
        ({3: "9"}, "category 9 does not name one of the 4 categories"),
        ({4: "zz"}, "not a finite number"),
    ],
    ids=["missing-region", "unknown-category", "malformed"],
)
def test_bad_house_line_is_named_and_nothing_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys, replace: dict[int, str], message: str
) -> None:
    root = make_root(tmp_path, [HOUSE_A, HOUSE_B])
    path = house_path(root, "houseA")
    line = corrupt_object_line(path, replace)
    assert run_cli(monkeypatch, "build-com", "--data", root) == 1
    err = capsys.readouterr().err
    assert f"{path}:{line}" in err and message in err
    assert outputs_left(root) == []


def test_missing_house_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    root = make_root(tmp_path, [HOUSE_A], train=["houseA", "houseZ"])
    assert run_cli(monkeypatch, "build-com", "--data", root) == 1
    err = capsys.readouterr().err
    assert "house file not found" in err and str(house_path(root, "houseZ")) in err
    assert outputs_left(root) == []


def test_failure_while_writing_leaves_no_output(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = make_root(tmp_path, [HOUSE_A, HOUSE_B])

    def broken(*args, **kwargs):
        raise DataError("figure failed")

    monkeypatch.setattr("vnla_tools.com.outputs.plot_com_heatmap", broken)
    assert run_cli(monkeypatch, "build-com", "--data", root) == 1
    assert outputs_left(root) == []


def test_bad_crop_is_rejected_before_writing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    root = make_root(tmp_path, [HOUSE_A, HOUSE_B])
    assert run_cli(monkeypatch, "build-com", "--data", root, "--crop", "0:400,0:10") == 1
    assert "outside the 289x289 matrix" in capsys.readouterr().err
    assert outputs_left(root) == []


def test_same_inputs_same_bytes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = make_root(tmp_path, [HOUSE_A, HOUSE_B])
    for name in ("first", "second"):
        assert (
            run_cli(
                monkeypatch,
                "build-com",
                "--data",
                root,
                "--split",
                "all",
                "--norm",
                "row",
                "--out",
                root / "com" / name,
            )
            == 0
        )
    first, second = ComPaths(root / "com" / "first"), ComPaths(root / "com" / "second")
    for a, b in zip(first.all(), second.all()):
        if a.suffix != ".json":
            assert a.read_bytes() == b.read_bytes(), a.name
    assert json.loads(first.manifest.read_text())["norm"] == "row"


def test_unknown_region_letter_names_the_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    root = make_root(tmp_path, [HOUSE_A, HOUSE_B])
    path = house_path(root, "houseB")
    lines = path.read_text().splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("R "))
    tokens = lines[k].split()
    tokens[5] = "q"
    lines[k] = " ".join(tokens)
    path.write_text("\n".join(lines) + "\n")
    assert run_cli(monkeypatch, "build-com", "--data", root, "--variant", "ro") == 1
    err = capsys.readouterr().err
    assert f"{path}:{k + 1}" in err and "unknown region label letter 'q'" in err
    assert outputs_left(root) == []


ROOM_LETTERS = region_letters()


@st.composite
def random_house(draw: st.DrawFn) -> House:
    letters = draw(st.lists(st.sampled_from(ROOM_LETTERS), min_size=1, max_size=5))
    objects = draw(
        st.lists(st.tuples(st.integers(-1, len(letters) - 1), st.integers(-1, len(CATEGORIES) - 1)), max_size=15)
    )
    return make_house("h", letters, objects)


def loop_ro_counts(houses: list[House], wrap: bool) -> dict[tuple[int, int], int]:
    """COM-RO counts by the definition, one region at a time (only non-zero entries)."""
    type_of_row = [accepted_objects().index(name) if name != "wall" else None for _, name in CATEGORIES]
    counts: dict[tuple[int, int], int] = {}
    for house in houses:
        letters = house.regions["label"].tolist()
        sets: list[set[int]] = [set() for _ in letters]
        for region, category in zip(house.objects["region"], house.objects["category"]):
            if wrap:
                region, category = region % len(letters), category % len(CATEGORIES)
            if region >= 0 and category >= 0 and type_of_row[category] is not None:
                sets[region].add(type_of_row[category])
        for letter, present in zip(letters, sets):
            room = 289 + ROOM_LETTERS.index(letter)
            for i in present:
                counts[(room, i)] = counts.get((room, i), 0) + 1
                counts[(i, room)] = counts.get((i, room), 0) + 1
                counts[(room, room)] = counts.get((room, room), 0) + 1
                for j in present:
                    counts[(i, j)] = counts.get((i, j), 0) + 1
    return counts


@settings(max_examples=25, deadline=None)
@given(st.lists(random_house(), min_size=1, max_size=3), st.booleans())
def test_ro_counts_match_the_definition_loop(houses: list[House], wrap: bool) -> None:
    _, _, c = build_com(houses, "ro", "pmi", region_minus_one="wrap" if wrap else "skip")
    expected = loop_ro_counts(houses, wrap)
    assert {(int(i), int(j)): int(c[i, j]) for i, j in zip(*np.nonzero(c))} == expected


def test_default_prefix_names_the_split_of_the_houses(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """--split all (the released scripts' 90 houses) does not overwrite the training-split matrix."""
    root = make_root(tmp_path, [HOUSE_A, HOUSE_B], train=["houseA"])
    (root / "splits" / "scenes_test.txt").write_text("houseB\n")
    (root / "connectivity" / "scans.txt").write_text("houseA\nhouseB\n")
    assert run_cli(monkeypatch, "build-com", "--data", root) == 0
    assert run_cli(monkeypatch, "build-com", "--data", root, "--split", "all") == 0
    train, every = ComPaths(root / "com" / "com_pmi"), ComPaths(root / "com" / "com_pmi_all")
    assert train.pt.is_file() and every.pt.is_file()
    assert json.loads(train.manifest.read_text())["houses"] == ["houseA"]
    assert json.loads(every.manifest.read_text())["houses"] == ["houseA", "houseB"]
