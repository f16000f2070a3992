"""Matterport ``.house`` files (ASCII 1.1 read/write, 1.0 read-only), docs/reference/formats.md §1.

A :class:`House` holds one pandas DataFrame per block. Columns (``index`` is token 1 = the row's
position in its block, except for panoramas where ``index`` is token 2; ``-1`` means "none"):

================  ==============================================================================
``levels``        index, num_regions, label, px, py, pz, xlo, ylo, zlo, xhi, yhi, zhi
``regions``       index, level, label (letter), px, py, pz, xlo, ylo, zlo, xhi, yhi, zhi, height;
                  derived: room_name (VNLA name, '' for non-goal letters)
``portals``       index, region0, region1, label, p0x, p0y, p0z, p1x, p1y, p1z
``surfaces``      index, region, label, px, py, pz, nx, ny, nz, xlo, ylo, zlo, xhi, yhi, zhi
``vertices``      index, surface, label, px, py, pz, nx, ny, nz
``panoramas``     name (viewpoint id, 32 hex chars), index, region, px, py, pz
``images``        index, panorama, name, camera (0-2), yaw (0-5), e00..e33 (extrinsic, row-major),
                  k00..k22 (intrinsic), width, height, px, py, pz
``categories``    index, category_mapping_index, category_mapping_name, mpcat40_index, mpcat40_name
``objects``       index, region, category, cx, cy, cz, a0x, a0y, a0z, a1x, a1y, a1z, rx, ry, rz
``segments``      index, object, id, area, px, py, pz, xlo, ylo, zlo, xhi, yhi, zhi
================  ==============================================================================

Integer columns are int64, numbers float64, text columns str. In text fields ``-`` in the file is
``''`` in the table; category and mpcat40 names are written with ``#`` for spaces. The reserved
"zero" tokens are checked to be numbers and written back as ``0``.

Building a house to write (what the synthetic world does)::

    house = House(
        name="scan1", label="-", bbox=(0, 0, 0, 10, 8, 3),
        levels=pd.DataFrame({"label": ["-"], "px": [5.0], ...}),        # index defaults to row position
        regions=pd.DataFrame({"level": [0, 0], "label": ["k", "l"], "px": ..., "height": ...}),
        panoramas=pd.DataFrame({"name": [vp0, vp1], "region": [0, 1], "px": ..., "py": ..., "pz": ...}),
        categories=..., objects=...,
    )
    write_house(path, house)

Any table left out is empty; ``index`` columns may be left out (they default to the row
position); derived columns (``room_name``) are computed; every other column must be given.
:func:`write_house` prints every float with ``repr`` (the shortest text that reads back as the
same float64), so ``read_house(write_house(h)) == h`` exactly (:meth:`House.equals`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np
import pandas as pd

from vnla_tools.errors import DataError
from vnla_tools.io.atomic import atomic_output
from vnla_tools.io.labels import region_letters, room_name

# Token kinds: i int, f float, s text ('-' = empty), c category name ('#' = space), l region letter,
# n panorama name (32 hex), z reserved zero.
_BBOX = [("xlo", "f"), ("ylo", "f"), ("zlo", "f"), ("xhi", "f"), ("yhi", "f"), ("zhi", "f")]
_POS = [("px", "f"), ("py", "f"), ("pz", "f")]
_NORMAL = [("nx", "f"), ("ny", "f"), ("nz", "f")]


def _zeros(count: int, start: int) -> list[tuple[str, str]]:
    return [(f"reserved{start + k}", "z") for k in range(count)]


@dataclass(frozen=True)
class _Block:
    table: str  # House attribute
    letters: tuple[str, ...]  # accepted line letters
    count_field: str  # H-line count that sizes the block
    tokens: tuple[tuple[str, str], ...]  # (name, kind) of tokens 1..n-1

    @property
    def ntokens(self) -> int:
        return len(self.tokens) + 1

    @property
    def columns(self) -> list[str]:
        return [name for name, kind in self.tokens if kind != "z"]

    def kind(self, column: str) -> str:
        return dict(self.tokens)[column]


_BLOCKS = (
    _Block(
        "levels",
        ("L",),
        "num_levels",
        (("index", "i"), ("num_regions", "i"), ("label", "s"), *_POS, *_BBOX, *_zeros(5, 13)),
    ),
    _Block(
        "regions",
        ("R",),
        "num_regions",
        (("index", "i"), ("level", "i"), *_zeros(2, 3), ("label", "l"), *_POS, *_BBOX, ("height", "f"), *_zeros(4, 16)),
    ),
    _Block(
        "portals",
        ("P", "R"),
        "num_portals",
        (
            ("index", "i"),
            ("region0", "i"),
            ("region1", "i"),
            ("label", "s"),
            *[(f"p{c}{a}", "f") for c in "01" for a in "xyz"],
            *_zeros(4, 11),
        ),
    ),
    _Block(
        "surfaces",
        ("S",),
        "num_surfaces",
        (("index", "i"), ("region", "i"), *_zeros(1, 3), ("label", "s"), *_POS, *_NORMAL, *_BBOX, *_zeros(5, 17)),
    ),
    _Block(
        "vertices",
        ("V",),
        "num_vertices",
        (("index", "i"), ("surface", "i"), ("label", "s"), *_POS, *_NORMAL, *_zeros(3, 10)),
    ),
    _Block(
        "panoramas",
        ("P",),
        "num_panoramas",
        (("name", "n"), ("index", "i"), ("region", "i"), *_zeros(1, 4), *_POS, *_zeros(5, 8)),
    ),
    _Block(
        "images",
        ("I",),
        "num_images",
        (
            ("index", "i"),
            ("panorama", "i"),
            ("name", "s"),
            ("camera", "i"),
            ("yaw", "i"),
            *[(f"e{r}{c}", "f") for r in range(4) for c in range(4)],
            *[(f"k{r}{c}", "f") for r in range(3) for c in range(3)],
            ("width", "i"),
            ("height", "i"),
            *_POS,
            *_zeros(5, 36),
        ),
    ),
    _Block(
        "categories",
        ("C",),
        "num_categories",
        (
            ("index", "i"),
            ("category_mapping_index", "i"),
            ("category_mapping_name", "c"),
            ("mpcat40_index", "i"),
            ("mpcat40_name", "c"),
            *_zeros(5, 6),
        ),
    ),
    _Block(
        "objects",
        ("O",),
        "num_objects",
        (
            ("index", "i"),
            ("region", "i"),
            ("category", "i"),
            *[(f"{v}{a}", "f") for v in ("c", "a0", "a1", "r") for a in "xyz"],
            *_zeros(8, 16),
        ),
    ),
    _Block(
        "segments",
        ("E",),
        "num_segments",
        (("index", "i"), ("object", "i"), ("id", "i"), ("area", "f"), *_POS, *_BBOX, *_zeros(5, 14)),
    ),
)
BLOCKS = {b.table: b for b in _BLOCKS}
TABLES = tuple(b.table for b in _BLOCKS)

# H line counts, in token order 3..12 (1.1) and the 1.0 subset.
_H_COUNTS_11 = (
    "num_images",
    "num_panoramas",
    "num_vertices",
    "num_surfaces",
    "num_segments",
    "num_objects",
    "num_categories",
    "num_regions",
    "num_portals",
    "num_levels",
)
_H_COUNTS_10 = ("num_images", "num_panoramas", "num_vertices", "num_surfaces", "num_regions", "num_levels")
# Cross references checked after parsing: (table, column, referenced table).
_REFERENCES = (
    ("regions", "level", "levels"),
    ("portals", "region0", "regions"),
    ("portals", "region1", "regions"),
    ("surfaces", "region", "regions"),
    ("vertices", "surface", "surfaces"),
    ("panoramas", "region", "regions"),
    ("images", "panorama", "panoramas"),
    ("objects", "region", "regions"),
    ("objects", "category", "categories"),
    ("segments", "object", "objects"),
)
_HEX32 = re.compile(r"[0-9a-fA-F]{32}")
_DERIVED = {"regions": ("room_name",)}


def _dtype(kind: str) -> str:
    return {"i": "int64", "f": "float64"}.get(kind, "str")


def empty_table(table: str) -> pd.DataFrame:
    """An empty table of the given block with the right columns and dtypes."""
    block = BLOCKS[table]
    frame = pd.DataFrame({c: pd.Series([], dtype=_dtype(block.kind(c))) for c in block.columns})
    return _add_derived(table, frame)


def _add_derived(table: str, frame: pd.DataFrame) -> pd.DataFrame:
    if table == "regions":
        frame["room_name"] = pd.Series([room_name(x) for x in frame["label"]], index=frame.index, dtype="str")
    return frame


def _normalise(table: str, frame: pd.DataFrame | None) -> pd.DataFrame:
    """Check columns, fill a missing ``index`` with row positions, cast dtypes, compute derived columns."""
    if frame is None:
        return empty_table(table)
    block = BLOCKS[table]
    frame = frame.reset_index(drop=True)
    if "index" not in frame.columns:
        frame = frame.assign(index=np.arange(len(frame), dtype=np.int64))
    missing = [c for c in block.columns if c not in frame.columns]
    if missing:
        raise DataError(f"{table} table lacks column(s) {', '.join(missing)}", field=missing[0])
    out = {}
    for column in block.columns:
        kind = block.kind(column)
        try:
            out[column] = frame[column].astype(_dtype(kind))
        except (TypeError, ValueError):
            raise DataError(f"{table} table: column cannot be cast to {_dtype(kind)}", field=column) from None
    result = pd.DataFrame(out)
    if table == "regions":
        letters = set(region_letters())
        bad = [x for x in result["label"] if x not in letters]
        if bad:
            raise DataError(f"regions table: unknown region label letter {bad[0]!r}", field="label")
    return _add_derived(table, result)


Bbox = tuple[float, float, float, float, float, float]  # xlo ylo zlo xhi yhi zhi


@dataclass
class House:
    """One parsed ``.house`` file; tables are normalised on construction (see module docstring)."""

    name: str
    label: str = ""
    bbox: Bbox = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    levels: pd.DataFrame = field(default=None, repr=False)
    regions: pd.DataFrame = field(default=None, repr=False)
    portals: pd.DataFrame = field(default=None, repr=False)
    surfaces: pd.DataFrame = field(default=None, repr=False)
    vertices: pd.DataFrame = field(default=None, repr=False)
    panoramas: pd.DataFrame = field(default=None, repr=False)
    images: pd.DataFrame = field(default=None, repr=False)
    categories: pd.DataFrame = field(default=None, repr=False)
    objects: pd.DataFrame = field(default=None, repr=False)
    segments: pd.DataFrame = field(default=None, repr=False)
    version: str = "1.1"

    def __post_init__(self) -> None:
        self.bbox = tuple(float(v) for v in self.bbox)  # type: ignore[assignment]
        if len(self.bbox) != 6:
            raise DataError("house bbox must have 6 numbers", field="bbox")
        for table in TABLES:
            setattr(self, table, _normalise(table, getattr(self, table)))

    def equals(self, other: House) -> bool:
        """Same header and identical tables (values and dtypes)."""
        if (self.name, self.label, self.bbox) != (other.name, other.label, other.bbox):
            return False
        return all(getattr(self, t).equals(getattr(other, t)) for t in TABLES)

    def counts(self) -> dict[str, int]:
        """Rows per table."""
        return {t: len(getattr(self, t)) for t in TABLES}


# ---------------------------------------------------------------- reading


_INT64 = (-(2**63), 2**63)


def _parse_number(token: str, kind: str) -> float | int:
    if kind == "i":
        value = int(token)
        if not _INT64[0] <= value < _INT64[1]:
            raise ValueError(token)
        return value
    number = float(token)
    if not np.isfinite(number):
        raise ValueError(token)
    return number


def _text(token: str, kind: str) -> str:
    text = "" if token == "-" else token
    return text.replace("#", " ") if kind == "c" else text


class _Reader:
    def __init__(self, path: Path, lines: list[tuple[int, list[str]]]) -> None:
        self.path = path
        self.lines = lines  # (line number, tokens), blank lines dropped
        self.pos = 0

    def error(self, message: str, line: int | None, field_name: str | None = None) -> DataError:
        return DataError(message, path=self.path, line=line, field=field_name)

    def header(self, version: str) -> tuple[dict[str, object], dict[str, int]]:
        if not self.lines:
            raise self.error("missing H line", None)
        number, tokens = self.lines[0]
        self.pos = 1
        counts = _H_COUNTS_11 if version == "1.1" else _H_COUNTS_10
        spec = [("name", "s"), ("label", "s")] + [(c, "d") for c in counts] + _zeros(5, 3 + len(counts))
        spec += _BBOX + _zeros(5, 9 + len(counts) + 5)
        if tokens[0] != "H":
            raise self.error(f"expected the H line, found a '{tokens[0]}' line", number, "H")
        values = self.tokens(number, tokens, spec, "H")
        head = {"name": values["name"], "label": values["label"], "bbox": tuple(values[k] for k, _ in _BBOX)}
        sizes = {c: 0 for c in _H_COUNTS_11}
        for c in counts:
            if values[c] < 0:
                raise self.error(f"negative count {values[c]}", number, c)
            sizes[c] = values[c]
        return head, sizes

    def tokens(self, number: int, tokens: list[str], spec: list[tuple[str, str]], what: str) -> dict:
        expected = len(spec) + 1
        if len(tokens) < expected:
            missing = spec[len(tokens) - 1][0]
            raise self.error(f"{what} line truncated: {len(tokens)} tokens, expected {expected}", number, missing)
        if len(tokens) > expected:
            raise self.error(f"{what} line has {len(tokens)} tokens, expected {expected}", number, "tokens")
        values: dict[str, object] = {}
        for (name, kind), token in zip(spec, tokens[1:]):
            if kind in "ifzd":
                try:
                    values[name] = _parse_number(token, "i" if kind in "id" else "f")
                except ValueError:
                    what_kind = "an integer" if kind in "id" else "a finite number"
                    raise self.error(f"{what} line: {token!r} is not {what_kind}", number, name) from None
            else:
                values[name] = _text(token, kind)
        return values

    def block(self, block: _Block, count: int, what: str) -> pd.DataFrame:
        start, end = self.pos, self.pos + count
        rows = self.lines[start:end]
        if len(rows) < count:
            last = self.lines[-1][0] if self.lines else None
            raise self.error(
                f"file ends inside the {block.table} block: H announces {count} {what} lines, found {len(rows)}",
                last,
                block.count_field,
            )
        for number, tokens in rows:
            if tokens[0] not in block.letters or len(tokens) != block.ntokens:
                self.misplaced(block, count, number, tokens)
        self.pos = end
        columns = block.columns
        if not rows:
            return empty_table(block.table)
        matrix = list(zip(*(tokens[1:] for _, tokens in rows)))  # one tuple of tokens per column
        data: dict[str, object] = {}
        for position, (name, kind) in enumerate(block.tokens):
            column = matrix[position]
            if kind in "ifz":
                data[name] = self.numbers(column, kind, rows, name, block)
            elif kind == "n":
                for (number, _), token in zip(rows, column):
                    if not _HEX32.fullmatch(token):
                        raise self.error(f"panorama name {token!r} is not 32 hex characters", number, name)
                data[name] = list(column)
            elif kind == "l":
                letters = set(region_letters())
                for (number, _), token in zip(rows, column):
                    if token not in letters:
                        raise self.error(f"unknown region label letter {token!r}", number, name)
                data[name] = list(column)
            else:
                data[name] = [_text(t, kind) for t in column]
        frame = pd.DataFrame({c: pd.Series(data[c], dtype=_dtype(block.kind(c))) for c in columns})
        return _add_derived(block.table, frame)

    def numbers(self, column: tuple[str, ...], kind: str, rows: list, name: str, block: _Block) -> np.ndarray:
        dtype = np.int64 if kind == "i" else np.float64
        try:
            values = np.fromiter(map(int if kind == "i" else float, column), dtype=dtype, count=len(column))
            if kind == "i" or np.isfinite(values).all():
                return values
        except (ValueError, OverflowError):
            pass
        for (number, _), token in zip(rows, column):  # slow path: find the offending token
            try:
                _parse_number(token, "i" if kind == "i" else "f")
            except ValueError:
                what_kind = "an integer" if kind == "i" else "a finite number"
                raise self.error(f"{block.letters[0]} line: {token!r} is not {what_kind}", number, name) from None
        raise AssertionError("unreachable: every token parsed on the slow path")

    def misplaced(self, block: _Block, count: int, number: int, tokens: list[str]) -> None:
        letter, n = tokens[0], len(tokens)
        if letter in block.letters and not _other_block_shape(block, letter, n):
            if n < block.ntokens:
                raise self.error(
                    f"{letter} line truncated: {n} tokens, expected {block.ntokens}", number, block.tokens[n - 1][0]
                )
            raise self.error(f"{letter} line has {n} tokens, expected {block.ntokens}", number, "tokens")
        raise self.error(
            f"H announces {count} {block.table} lines, but line {number} is a '{letter}' line with {n} tokens",
            number,
            block.count_field,
        )


def _other_block_shape(block: _Block, letter: str, n: int) -> bool:
    """Whether a line with this letter and token count would fit another block."""
    return any(b is not block and letter in b.letters and n == b.ntokens for b in _BLOCKS)


def _check_rows(reader: _Reader, tables: dict[str, pd.DataFrame], first_line: dict[str, list[int]]) -> None:
    for table, frame in tables.items():
        if len(frame) and not np.array_equal(frame["index"].to_numpy(), np.arange(len(frame))):
            k = int(np.argmax(frame["index"].to_numpy() != np.arange(len(frame))))
            raise reader.error(
                f"{table}: index {frame['index'].iat[k]} does not match position {k} in its block",
                first_line[table][k],
                "index",
            )
    images = tables["images"]
    for column, high in (("camera", 2), ("yaw", 5)):
        bad = np.nonzero((images[column].to_numpy() < 0) | (images[column].to_numpy() > high))[0]
        if len(bad):
            raise reader.error(f"image {column} must be in 0..{high}", first_line["images"][bad[0]], column)
    for table, column, target in _REFERENCES:
        values = tables[table][column].to_numpy()
        bad = np.nonzero((values < -1) | (values >= len(tables[target])))[0]
        if len(bad):
            raise reader.error(
                f"{table}: {column} {values[bad[0]]} does not name one of the {len(tables[target])} {target}",
                first_line[table][bad[0]],
                column,
            )


def read_house(path: str | Path) -> House:
    """Read and validate a ``.house`` file; any problem raises :class:`DataError` with line and field."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError("house file not found", path=path) from None
    except UnicodeDecodeError:
        raise DataError("house file is not UTF-8 text", path=path) from None
    raw = text.splitlines()
    if not raw or raw[0].split() not in (["ASCII", "1.1"], ["ASCII", "1.0"]):
        raise DataError("first line must be 'ASCII 1.1' (or 'ASCII 1.0')", path=path, line=1, field="header")
    version = raw[0].split()[1]
    lines = [(k, line.split()) for k, line in enumerate(raw[1:], start=2) if line.strip()]
    reader = _Reader(path, lines)
    head, sizes = reader.header(version)
    tables: dict[str, pd.DataFrame] = {}
    first_line: dict[str, list[int]] = {}
    for block in _BLOCKS:
        count = sizes[block.count_field]
        first_line[block.table] = [n for n, _ in lines[reader.pos : reader.pos + count]]
        tables[block.table] = reader.block(block, count, block.table)
    if reader.pos < len(lines):
        number, tokens = lines[reader.pos]
        raise reader.error(
            f"line after the last block announced by H (a '{tokens[0]}' line); the H counts do not match the file",
            number,
            "H",
        )
    _check_rows(reader, tables, first_line)
    house = House.__new__(House)
    house.name, house.label, house.bbox = str(head["name"]), str(head["label"]), cast(Bbox, head["bbox"])
    house.version = version
    for table, frame in tables.items():
        setattr(house, table, frame)
    return house


# ---------------------------------------------------------------- writing


def _format_column(values: pd.Series, kind: str, table: str, column: str) -> list[str]:
    if kind == "i":
        return [str(int(v)) for v in values]
    if kind == "f":
        array = values.to_numpy(dtype=np.float64)
        if not np.isfinite(array).all():
            raise DataError(f"{table} table: non-finite number", field=column)
        return [repr(float(v)) for v in array]
    out = []
    for v in values:
        text = str(v)
        if kind == "n" and not _HEX32.fullmatch(text):
            raise DataError(f"{table} table: panorama name {text!r} is not 32 hex characters", field=column)
        if kind == "c":
            if "#" in text:
                raise DataError(f"{table} table: {text!r} contains '#' (it reads back as a space)", field=column)
            text = text.replace(" ", "#")
        if kind in "sc" and text == "-":
            raise DataError(f"{table} table: '-' cannot be written (it reads back as empty)", field=column)
        if any(ch.isspace() for ch in text):
            raise DataError(f"{table} table: {text!r} contains whitespace", field=column)
        out.append("-" if text == "" else text)
    return out


def _block_lines(block: _Block, frame: pd.DataFrame, letter: str) -> list[str]:
    if not len(frame):
        return []
    cells = []
    for name, kind in block.tokens:
        if kind == "z":
            cells.append(["0"] * len(frame))
        else:
            cells.append(_format_column(frame[name], kind, block.table, name))
    return [" ".join((letter, *row)) for row in zip(*cells)]


def house_text(house: House, portal_letter: str = "P") -> str:
    """The ASCII 1.1 text of ``house``; ``portal_letter='R'`` reproduces the reference writer's quirk."""
    if portal_letter not in ("P", "R"):
        raise DataError("portal letter must be 'P' or 'R'", field="portal_letter")
    house = House(house.name, house.label, house.bbox, **{t: getattr(house, t) for t in TABLES})
    counts = {b.count_field: len(getattr(house, b.table)) for b in _BLOCKS}
    head = [house.name, house.label]
    head = [_format_column(pd.Series([v]), "s", "house", k)[0] for v, k in zip(head, ("name", "label"))]
    bbox = [repr(float(v)) for v in house.bbox]
    h_line = " ".join(["H", *head, *(str(counts[c]) for c in _H_COUNTS_11), *["0"] * 5, *bbox, *["0"] * 5])
    lines = ["ASCII 1.1", h_line]
    for block in _BLOCKS:
        letter = portal_letter if block.table == "portals" else block.letters[0]
        lines.extend(_block_lines(block, getattr(house, block.table), letter))
    return "\n".join(lines) + "\n"


def write_house(path: str | Path, house: House, portal_letter: str = "P") -> None:
    """Atomically write ``house`` as ASCII 1.1 (floats via ``repr``, so reading it back is exact)."""
    text = house_text(house, portal_letter)
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
