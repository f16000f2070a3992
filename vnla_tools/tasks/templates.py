"""Instruction text of the original VNLA datasets (docs/reference/datasets.md §1).

- AskNav: ``find <obj> in <room> .``
- NoRoom: ``find <obj> .``

``<obj>`` is ``a <label>`` / ``an <label>`` by the label's leading vowel *sound* for singular labels
and the bare label for plural labels (``books``, ``clothes``). ``<room>`` is ``the <room name>`` when
the house has exactly one region with that label, else ``one of the <plural>`` (every alternative of
a multi-name room pluralised: ``one of the laundryrooms or mudrooms``).
"""

from __future__ import annotations

from vnla_tools.errors import DataError
from vnla_tools.io.labels import room_name, room_plural

# Head nouns that are plural without a final "s" pattern we can detect, or whose "s" is not a plural.
_IRREGULAR_PLURALS = frozenset({"clothes"})
_SINGULAR_S_ENDINGS = ("ss", "us", "is")
# Leading vowels pronounced with a consonant sound ("a unit", "a euro", "a one-way sign").
_CONSONANT_SOUND_PREFIXES = ("uni", "use", "usu", "ute", "uti", "ure", "eu", "ewe", "one", "once")
# Leading consonants that are silent ("an hour").
_VOWEL_SOUND_PREFIXES = ("hour", "honest", "honor", "honour", "heir")


def head_noun(label: str) -> str:
    """The noun that decides number: the last word before any ``of`` (``chest of drawers`` -> ``chest``)."""
    words = label.split()
    if not words:
        raise DataError("empty object label", field="object_name")
    if "of" in words[1:]:
        words = words[: words.index("of", 1)]
    return words[-1]


def is_plural(label: str) -> bool:
    """Whether an object label is a plural noun phrase (``books``, ``kitchen utensils``, ``clothes``)."""
    head = head_noun(label).lower()
    if head in _IRREGULAR_PLURALS:
        return True
    return head.endswith("s") and not head.endswith(_SINGULAR_S_ENDINGS) and len(head) > 2


def indefinite_article(word: str) -> str:
    """``an`` before a vowel sound, else ``a``."""
    lower = word.lower()
    if lower.startswith(_VOWEL_SOUND_PREFIXES):
        return "an"
    if lower.startswith(_CONSONANT_SOUND_PREFIXES):
        return "a"
    return "an" if lower[:1] in "aeiou" else "a"


def object_phrase(label: str) -> str:
    """``a chair`` / ``an armchair`` / ``books``."""
    if is_plural(label):
        return label
    return f"{indefinite_article(label)} {label}"


def room_phrase(letter: str, regions_with_letter: int) -> str:
    """``the kitchen`` when the house has exactly one region of that label, else ``one of the kitchens``."""
    name, plural = room_name(letter), room_plural(letter)
    if not name:
        raise DataError(f"region label {letter!r} is not a goal room", field="end_region_name")
    if regions_with_letter < 1:
        raise DataError(f"the house has no region labelled {letter!r}", field="end_regions")
    return f"the {name}" if regions_with_letter == 1 else f"one of the {plural}"


def asknav_instruction(label: str, letter: str, regions_with_letter: int) -> str:
    """``find an armchair in the living room .`` / ``find a painting in one of the dining rooms .``"""
    return f"find {object_phrase(label)} in {room_phrase(letter, regions_with_letter)} ."


def noroom_instruction(label: str) -> str:
    """``find an armchair .``"""
    return f"find {object_phrase(label)} ."
