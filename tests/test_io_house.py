"""``.house`` reader/writer: exact round trips, and every malformed input gives a located DataError."""

from __future__ import annotations

import string

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vnla_tools.errors import DataError
from vnla_tools.io.house import BLOCKS, TABLES, House, empty_table, house_text, read_house, write_house
from vnla_tools.io.labels import region_letters
from vnla_tools.io.panorama_regions import (
    panorama_region_table,
    panorama_to_region,
    panorama_to_region_index,
    read_panorama_to_region,
    write_panorama_to_region,
)

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
FLOATS = st.floats(allow_nan=False, allow_infinity=False, width=64)
WORD = st.text(alphabet=string.ascii_letters + string.digits + "_/#.()-", min_size=0, max_size=8).filter(
    lambda s: s != "-"
)
CATEGORY = st.text(alphabet=string.ascii_letters + " /_", min_size=0, max_size=12)
HEX32 = st.text(alphabet="0123456789abcdef", min_size=32, max_size=32)
# Referenced table of each reference column (the rest are free integers).
REFS = {
    ("regions", "level"): "levels",
    ("portals", "region0"): "regions",
    ("portals", "region1"): "regions",
    ("surfaces", "region"): "regions",
    ("vertices", "surface"): "surfaces",
    ("panoramas", "region"): "regions",
    ("images", "panorama"): "panoramas",
    ("objects", "region"): "regions",
    ("objects", "category"): "categories",
    ("segments", "object"): "objects",
}


@st.composite
def houses(draw: st.DrawFn) -> House:
    sizes = {t: draw(st.integers(0, 4 if t not in ("panoramas", "objects") else 6)) for t in TABLES}
    tables = {}
    for table in TABLES:
        block = BLOCKS[table]
        n = sizes[table]
        data: dict[str, list] = {}
        for column in block.columns:
            kind = block.kind(column)
            if column == "index":
                data[column] = list(range(n))
            elif (table, column) in REFS:
                data[column] = draw(st.lists(st.integers(-1, sizes[REFS[table, column]] - 1), min_size=n, max_size=n))
            elif table == "images" and column in ("camera", "yaw"):
                data[column] = draw(st.lists(st.integers(0, 2 if column == "camera" else 5), min_size=n, max_size=n))
            elif kind == "i":
                data[column] = draw(st.lists(st.integers(-(2**63), 2**63 - 1), min_size=n, max_size=n))
            elif kind == "f":
                data[column] = draw(st.lists(FLOATS, min_size=n, max_size=n))
            elif kind == "l":
                data[column] = draw(st.lists(st.sampled_from(region_letters()), min_size=n, max_size=n))
            elif kind == "n":
                data[column] = draw(st.lists(HEX32, min_size=n, max_size=n, unique=True))
            elif kind == "c":
                data[column] = draw(st.lists(CATEGORY, min_size=n, max_size=n))
            else:
                data[column] = draw(st.lists(WORD, min_size=n, max_size=n))
        tables[table] = pd.DataFrame(data) if n else None
    bbox = tuple(draw(st.lists(FLOATS, min_size=6, max_size=6)))
    return House(draw(WORD), draw(WORD), bbox, **tables)


def line_kinds(house: House) -> list[tuple[str, str]]:
    """(table, letter) of every line after the ASCII line, in file order."""
    kinds = [("H", "H")]
    for table in TABLES:
        kinds += [(table, "")] * len(getattr(house, table))
    return kinds


@SETTINGS
@given(house=houses(), portal_letter=st.sampled_from("PR"))
def test_round_trip_is_exact(tmp_path, house, portal_letter):
    path = tmp_path / "x.house"
    write_house(path, house, portal_letter=portal_letter)
    back = read_house(path)
    assert back.equals(house)
    assert house_text(back, portal_letter) == path.read_text()


def _data_line(draw: st.DrawFn, house: House) -> tuple[int, str]:
    kinds = line_kinds(house)
    k = draw(st.integers(1, len(kinds) - 1)) if len(kinds) > 1 else 0
    return k + 2, kinds[k][0]  # 1-based line number (line 1 = ASCII), table


@SETTINGS
@given(house=houses(), data=st.data())
def test_truncated_or_padded_line_is_located(tmp_path, house, data):
    lines = house_text(house).splitlines()
    number, table = _data_line(data.draw, house)
    tokens = lines[number - 1].split()
    if data.draw(st.booleans()):
        cut = data.draw(st.integers(1, len(tokens) - 1))
        lines[number - 1] = " ".join(tokens[:cut])
    else:
        lines[number - 1] += " 0"
    path = tmp_path / "bad.house"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError) as err:
        read_house(path)
    assert err.value.line == number and err.value.path == str(path) and err.value.field


@SETTINGS
@given(house=houses(), data=st.data())
def test_bad_number_names_line_and_field(tmp_path, house, data):
    number, table = _data_line(data.draw, house)
    if table == "H":
        return
    block = BLOCKS[table]
    numeric = [(k, name) for k, (name, kind) in enumerate(block.tokens, start=1) if kind in "ifz"]
    position, name = data.draw(st.sampled_from(numeric))
    bad = data.draw(st.sampled_from(["abc", "1..2", "nan", "inf", "", "0x1"]))
    if bad == "" or (bad in ("nan", "inf") and block.kind(name) == "i"):
        bad = "12.5x"
    if block.kind(name) == "i" and data.draw(st.booleans()):
        bad = "1.5"
    lines = house_text(house).splitlines()
    tokens = lines[number - 1].split()
    tokens[position] = bad
    lines[number - 1] = " ".join(tokens)
    path = tmp_path / "bad.house"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError) as err:
        read_house(path)
    assert (err.value.line, err.value.field) == (number, name)


@SETTINGS
@given(house=houses(), data=st.data())
def test_h_counts_must_match(tmp_path, house, data):
    lines = house_text(house).splitlines()
    head = lines[1].split()
    position = data.draw(st.integers(3, 12))
    delta = data.draw(st.sampled_from([-1, 1, 2]))
    if int(head[position]) + delta < 0:
        delta = 1
    head[position] = str(int(head[position]) + delta)
    lines[1] = " ".join(head)
    path = tmp_path / "bad.house"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError) as err:
        read_house(path)
    assert err.value.line is not None and err.value.field


@SETTINGS
@given(house=houses(), data=st.data())
def test_random_token_damage_never_escapes_as_other_error(tmp_path, house, data):
    lines = house_text(house).splitlines()
    number = data.draw(st.integers(1, len(lines)))
    tokens = lines[number - 1].split()
    position = data.draw(st.integers(0, len(tokens) - 1))
    tokens[position] = data.draw(st.text(alphabet="0123456789-.eEabPRH#", min_size=1, max_size=6))
    lines[number - 1] = " ".join(tokens)
    path = tmp_path / "bad.house"
    path.write_text("\n".join(lines) + "\n")
    try:
        read_house(path)
    except DataError as exc:
        assert exc.line is not None


@pytest.mark.parametrize("first", ["ASCII 2.0", "ASCII", "ascii 1.1", "", "H x - 0"])
def test_wrong_header(tmp_path, first):
    path = tmp_path / "bad.house"
    path.write_text(first + "\n" + "\n".join(house_text(House("x")).splitlines()[1:]) + "\n")
    with pytest.raises(DataError) as err:
        read_house(path)
    assert (err.value.line, err.value.field) == (1, "header")


def small_house() -> House:
    pos = {c: [0.0, 1.0] for c in ("px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi")}
    return House(
        "scanA",
        "",
        (0, 0, 0, 5, 5, 3),
        levels=pd.DataFrame({"num_regions": [0], "label": [""], **{k: v[:1] for k, v in pos.items()}}),
        regions=pd.DataFrame({"level": [0, 0], "label": ["k", "l"], "height": [2.5, 2.5], **pos}),
        portals=pd.DataFrame(
            {"region0": [0], "region1": [1], "label": ["door"], **{f"p{c}{a}": [0.5] for c in "01" for a in "xyz"}}
        ),
        panoramas=pd.DataFrame(
            {
                "name": ["a" * 32, "b" * 32, "c" * 32],
                "region": [0, 1, -1],
                "px": [0.0, 1.0, 2.0],
                "py": [0.0, 0.0, 0.0],
                "pz": [1.5, 1.5, 1.5],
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
            {"region": [1], "category": [0], **{f"{v}{a}": [0.25] for v in ("c", "a0", "a1", "r") for a in "xyz"}}
        ),
    )


def test_constructed_house_tables():
    house = small_house()
    assert house.regions["room_name"].tolist() == ["kitchen", "living room"]
    assert house.regions["index"].tolist() == [0, 1]
    assert house.counts()["surfaces"] == 0 and list(house.surfaces.columns) == list(empty_table("surfaces").columns)
    assert house.categories["category_mapping_index"].dtype == np.int64
    with pytest.raises(DataError) as err:
        House("x", regions=pd.DataFrame({"level": [0], "label": ["k"]}))
    assert err.value.field == "px"
    with pytest.raises(DataError):
        House(
            "x",
            regions=pd.DataFrame(
                {
                    "level": [0],
                    "label": ["Q"],
                    "height": [1.0],
                    **{c: [0.0] for c in ("px", "py", "pz", "xlo", "ylo", "zlo", "xhi", "yhi", "zhi")},
                }
            ),
        )


def test_writer_rejects_unrepresentable_text(tmp_path):
    house = small_house()
    house.portals.loc[0, "label"] = "two words"
    with pytest.raises(DataError):
        write_house(tmp_path / "x.house", house)
    assert not (tmp_path / "x.house").exists()


def test_portal_written_as_r_and_cross_references(tmp_path):
    path = tmp_path / "x.house"
    write_house(path, small_house(), portal_letter="R")
    text = path.read_text()
    assert "\nR 0 0 1 door " in text
    assert read_house(path).equals(small_house())
    broken = text.replace("\nO 0 1 0 ", "\nO 0 7 0 ")
    path.write_text(broken)
    with pytest.raises(DataError) as err:
        read_house(path)
    assert err.value.field == "region" and err.value.line == len(text.splitlines())


def test_index_must_match_position(tmp_path):
    path = tmp_path / "x.house"
    text = house_text(small_house()).replace("\nR 1 0 ", "\nR 5 0 ")
    path.write_text(text)
    with pytest.raises(DataError) as err:
        read_house(path)
    assert err.value.field == "index" and err.value.line == 5


def test_read_version_1_0(tmp_path):
    path = tmp_path / "old.house"
    h = "H scanA - 0 1 0 0 1 1 0 0 0 0 0 0 0 0 5 5 3 0 0 0 0 0"
    lines = [
        "ASCII 1.0",
        h,
        "L 0 0 - 0 0 0 0 0 0 1 1 1 0 0 0 0 0",
        "R 0 0 0 0 k 1 1 1 0 0 0 2 2 2 2.5 0 0 0 0",
        "P " + "f" * 32 + " 0 0 0 1 1 1.5 0 0 0 0 0",
    ]
    path.write_text("\n".join(lines) + "\n")
    house = read_house(path)
    assert house.version == "1.0" and house.bbox == (0, 0, 0, 5, 5, 3)
    assert house.panoramas["name"].tolist() == ["f" * 32] and house.regions["label"].tolist() == ["k"]


def test_missing_file():
    with pytest.raises(DataError):
        read_house("/nonexistent/x.house")


def test_panorama_to_region_from_file_and_house(tmp_path):
    from vnla_tools.io.dataroot import DataRoot

    root = DataRoot(tmp_path)
    house = small_house()
    write_house(root.house_file("scanA"), house)
    from_house = panorama_to_region(root, "scanA")
    assert from_house == {"a" * 32: "k", "b" * 32: "l", "c" * 32: "-"}
    assert panorama_to_region_index(root, "scanA") == {"a" * 32: 0, "b" * 32: 1, "c" * 32: -1}
    write_panorama_to_region(root.panorama_to_region_file("scanA"), house)
    assert root.panorama_to_region_file("scanA").read_text().splitlines()[0] == "0 " + "a" * 32 + " 0 k"
    assert panorama_region_table(root, "scanA").equals(read_panorama_to_region(root.panorama_to_region_file("scanA")))
    assert panorama_to_region(root, "scanA") == from_house
    root.panorama_to_region_file("scanA").write_text("0 abc 0\n")
    with pytest.raises(DataError) as err:
        panorama_to_region(root, "scanA")
    assert (err.value.line, err.value.field) == (1, "label")
    with pytest.raises(DataError):
        panorama_to_region(root, "missing")
