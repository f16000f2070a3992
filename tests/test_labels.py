"""The shipped label tables agree with the real reference lists and with docs/reference/formats.md §1/§8."""

from __future__ import annotations

import pytest

from vnla_tools.errors import DataError
from vnla_tools.io import labels


def test_objects_match_reference_lists(real_root):
    expected = (real_root / "accepted_objects.txt").read_text().split("\n")
    assert labels.accepted_objects() == expected
    table = labels.object_table()
    mappings = [line.rsplit(" ", 1) for line in (real_root / "accepted_object_mappings.txt").read_text().splitlines()]
    assert table["label"].tolist() == [m[0] for m in mappings]
    assert table["category_mapping_index"].tolist() == [int(m[1]) for m in mappings]


def test_objects_against_category_mapping(real_root):
    import pandas as pd

    cm = pd.read_csv(real_root / "category_mapping.tsv", sep="\t", keep_default_na=False).set_index("index")
    table = labels.object_table()
    rows = cm.loc[table["category_mapping_index"]]
    assert table["category_mapping_name"].tolist() == rows["raw_category"].tolist()
    assert table["mpcat40_index"].tolist() == rows["mpcat40index"].tolist()
    assert table["mpcat40_name"].tolist() == rows["mpcat40"].tolist()


def test_object_table_shape_and_order():
    table = labels.object_table()
    assert len(table) == 289
    names = table["label"].tolist()
    assert names == sorted(names, key=lambda s: s.encode())
    assert table["category_mapping_index"].is_unique
    by_cm = labels.object_index_by_category_mapping()
    assert by_cm[191] == names.index("barricade")
    assert table.loc[names.index("shelf with clutter"), "category_mapping_name"] == "shelf /w clutter"


def test_region_letters_and_names():
    assert "".join(labels.region_letters()) == "abcdefghijklmnoprstuvwxyzBCDSZ-"
    assert len(labels.goal_room_letters()) == 26
    assert set(labels.region_letters()) - set(labels.goal_room_letters()) == {"x", "z", "D", "Z", "-"}
    assert labels.room_name("r") == "recreation room or game room"
    assert labels.room_name("x") == ""
    assert labels.room_plural("j") == "laundryrooms or mudrooms"
    assert labels.room_plural("p") == "porches or terraces or decks or driveways"
    assert labels.room_plural("y") == "balconies"
    assert labels.room_plural("s") == "staircases"
    words = labels.com_room_words()
    assert len(words) == 31 and words[0] == "bathroom" and words[-1] == "no label" and words[21] == "gym"
    with pytest.raises(DataError):
        labels.room_name("q")


def test_plurals_pluralise_every_alternative():
    table = labels.region_table()
    for name, plural in zip(table["vnla_name"], table["vnla_plural"]):
        assert len(name.split(" or ")) == len(plural.split(" or "))


def test_region_label_txt_round_trip(tmp_path):
    path = tmp_path / "region_label.txt"
    labels.write_region_label_txt(path)
    names = labels.read_region_label_txt(path)
    assert names == {l: labels.room_name(l) for l in labels.goal_room_letters()}
    (tmp_path / "bad.txt").write_text("'a' = bathroom\nnonsense\n")
    with pytest.raises(DataError) as err:
        labels.read_region_label_txt(tmp_path / "bad.txt")
    assert err.value.line == 2
