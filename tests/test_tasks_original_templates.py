"""Instruction templates of the original AskNav / NoRoom datasets (docs/reference/datasets.md §1)."""

from __future__ import annotations

import pytest

from vnla_tools.errors import DataError
from vnla_tools.io.labels import accepted_objects, goal_room_letters, room_plural
from vnla_tools.tasks.templates import (
    asknav_instruction,
    indefinite_article,
    is_plural,
    noroom_instruction,
    object_phrase,
    room_phrase,
)

PLURAL_LABELS = {
    "blinds",
    "books",
    "bottles",
    "boxes",
    "bushes",
    "candles",
    "clothes",
    "clothes hangers",
    "curtains",
    "drawers",
    "drums",
    "flowers",
    "hangers",
    "kitchen utensils",
    "pews",
    "pillows",
    "plants",
    "shelves",
    "shoes",
    "towels",
    "trees",
    "weights",
}


def test_plural_labels_of_the_accepted_objects():
    assert {label for label in accepted_objects() if is_plural(label)} == PLURAL_LABELS


@pytest.mark.parametrize("label", ["chest of drawers", "glass", "dress", "clothes dryer", "bottle of soap", "bus"])
def test_singular_labels_that_end_in_s_or_hold_a_plural(label):
    assert not is_plural(label)


@pytest.mark.parametrize(
    "label, phrase",
    [
        ("armchair", "an armchair"),
        ("umbrella", "an umbrella"),
        ("urn", "an urn"),
        ("easel", "an easel"),
        ("office chair", "an office chair"),
        ("chair", "a chair"),
        ("tv", "a tv"),
        ("kitchen center island", "a kitchen center island"),
        ("books", "books"),
        ("clothes", "clothes"),
        ("unicycle", "a unicycle"),
        ("hour glass", "an hour glass"),
    ],
)
def test_object_phrase(label, phrase):
    assert object_phrase(label) == phrase


def test_every_accepted_label_gets_an_by_leading_vowel():
    for label in accepted_objects():
        if not is_plural(label):
            assert indefinite_article(label) == ("an" if label[0] in "aeiou" else "a")


def test_examples_from_the_data():
    assert asknav_instruction("armchair", "l", 1) == "find an armchair in the living room ."
    assert asknav_instruction("painting", "d", 2) == "find a painting in one of the dining rooms ."
    assert (
        asknav_instruction("kitchen center island", "k", 3) == "find a kitchen center island in one of the kitchens ."
    )
    assert noroom_instruction("armchair") == "find an armchair ."
    assert noroom_instruction("books") == "find books ."


def test_multi_name_rooms_pluralise_every_alternative():
    assert room_phrase("j", 2) == "one of the laundryrooms or mudrooms"
    assert room_phrase("y", 3) == "one of the balconies"
    assert room_phrase("s", 2) == "one of the staircases"
    assert room_phrase("j", 1) == "the laundryroom or mudroom"
    for letter in goal_room_letters():
        assert room_phrase(letter, 2) == f"one of the {room_plural(letter)}"


def test_non_goal_rooms_and_absent_rooms_are_errors():
    with pytest.raises(DataError):
        room_phrase("z", 1)
    with pytest.raises(DataError):
        room_phrase("k", 0)
