"""Label tables the toolkit ships: the 289 accepted objects and the 31 region letters.

Both live in ``data_specs/`` as TSV files (docs/reference/formats.md §1 and §8, docs/reference/com.md §5):

- ``objects.tsv``: ``label, category_mapping_index, category_mapping_name, mpcat40_index,
  mpcat40_name`` in object-index order (ascending byte order of the label). ``category_mapping_name``
  is the ``raw_category`` of the matched ``category_mapping.tsv`` row (it differs from the label for
  the four manual entries, e.g. ``barricade`` -> ``baracade``).
- ``region_labels.tsv``: ``letter, matterport_name, vnla_name, vnla_plural, com_word`` in the COM
  index order ``a b c ... Z -``. ``vnla_name`` / ``vnla_plural`` are empty for the five letters that
  are never goal rooms.

Also reads and writes VNLA's ``region_label.txt`` line format (``'a' = bathroom (comment)``).
"""

from __future__ import annotations

import functools
from pathlib import Path

import pandas as pd

import data_specs
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import write_text

SPECS_DIR = Path(data_specs.__file__).parent
OBJECTS_FILE = SPECS_DIR / "objects.tsv"
REGION_LABELS_FILE = SPECS_DIR / "region_labels.tsv"

OBJECT_COLUMNS = ("label", "category_mapping_index", "category_mapping_name", "mpcat40_index", "mpcat40_name")
REGION_COLUMNS = ("letter", "matterport_name", "vnla_name", "vnla_plural", "com_word")


@functools.cache
def _rows(path: Path, columns: tuple[str, ...]) -> tuple[tuple[str, ...], ...]:
    lines = path.read_text(encoding="utf-8").splitlines()
    if not lines or tuple(lines[0].split("\t")) != columns:
        raise DataError(f"header must be {' '.join(columns)}", path=path, line=1)
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        cells = tuple(line.split("\t"))
        if len(cells) != len(columns):
            raise DataError(f"expected {len(columns)} tab-separated fields, got {len(cells)}", path=path, line=number)
        rows.append(cells)
    return tuple(rows)


def object_table() -> pd.DataFrame:
    """The 289 accepted objects, row position = object index (COM index space, docs/reference/com.md §1)."""
    frame = pd.DataFrame(list(_rows(OBJECTS_FILE, OBJECT_COLUMNS)), columns=list(OBJECT_COLUMNS))
    for column in ("category_mapping_index", "mpcat40_index"):
        frame[column] = frame[column].astype("int64")
    return frame


def accepted_objects() -> list[str]:
    """The 289 accepted object labels in index order (``accepted_objects.txt``)."""
    return [row[0] for row in _rows(OBJECTS_FILE, OBJECT_COLUMNS)]


def object_index_by_category_mapping() -> dict[int, int]:
    """``category_mapping_index`` (C-line token 2) -> accepted object index."""
    return {int(row[1]): i for i, row in enumerate(_rows(OBJECTS_FILE, OBJECT_COLUMNS))}


def region_table() -> pd.DataFrame:
    """The 31 region letters, row position = room index (COM-RO room ``r`` is item ``289 + r``)."""
    return pd.DataFrame(list(_rows(REGION_LABELS_FILE, REGION_COLUMNS)), columns=list(REGION_COLUMNS))


def region_letters() -> list[str]:
    """The 31 region label letters in COM index order: ``a b c ... z B C D S Z -``."""
    return [row[0] for row in _rows(REGION_LABELS_FILE, REGION_COLUMNS)]


def _region_row(letter: str) -> tuple[str, ...]:
    for row in _rows(REGION_LABELS_FILE, REGION_COLUMNS):
        if row[0] == letter:
            return row
    raise DataError(f"unknown region label letter {letter!r}", field="region_label")


def room_name(letter: str) -> str:
    """VNLA room name of a region letter (``''`` for letters that are never goal rooms)."""
    return _region_row(letter)[2]


def room_plural(letter: str) -> str:
    """Plural used in ``one of the <plural>`` instructions (``''`` for non-goal letters)."""
    return _region_row(letter)[3]


def goal_room_letters() -> list[str]:
    """The 26 letters with a VNLA room name (the dissertation's "26 room labels")."""
    return [row[0] for row in _rows(REGION_LABELS_FILE, REGION_COLUMNS) if row[2]]


def com_room_words() -> list[str]:
    """COM-WS room words in letter order (docs/reference/com.md §5)."""
    return [row[4] for row in _rows(REGION_LABELS_FILE, REGION_COLUMNS)]


def read_region_label_txt(path: str | Path) -> dict[str, str]:
    """Read VNLA's ``region_label.txt``: ``'<letter>' = <name> (<comment>)`` -> ``{letter: name}``.

    As VNLA's parser: the letter is character 1, the name runs from after ``= `` to `` (`` or the end.
    Blank lines are skipped; anything else that does not fit raises :class:`DataError`.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError("region label file not found", path=path) from None
    names: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        if len(line) < 3 or line[0] != "'" or line[2] != "'" or "= " not in line:
            raise DataError("expected \"'<letter>' = <name>\"", path=path, line=number)
        rest = line.split("= ", 1)[1]
        names[line[1]] = rest.split(" (", 1)[0].rstrip()
    return names


def write_region_label_txt(path: str | Path) -> None:
    """Write ``region_label.txt`` for the 26 goal rooms, Matterport meaning as the comment."""
    lines = [f"'{row[0]}' = {row[2]} ({row[1]})" for row in _rows(REGION_LABELS_FILE, REGION_COLUMNS) if row[2]]
    write_text(path, "\n".join(lines) + "\n")
