"""Viewpoint -> region mapping: ``panorama_to_region.txt`` or the ``.house`` file (docs/reference/formats.md §2).

The table form has columns ``panorama_index, viewpoint, region_index, label`` (one row per
panorama). VNLA uses ``viewpoint -> label`` (room *type*); ``region_index`` is kept for the
mapping variant. A panorama with region ``-1`` has label ``-``.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from vnla_tools.errors import DataError
from vnla_tools.io.atomic import write_text
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.house import House, read_house
from vnla_tools.io.labels import region_letters

COLUMNS = ("panorama_index", "viewpoint", "region_index", "label")


def read_panorama_to_region(path: str | Path) -> pd.DataFrame:
    """Parse ``panorama_to_region.txt``: four whitespace fields per line, validated."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataError("panorama_to_region file not found", path=path) from None
    letters = set(region_letters())
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        tokens = line.split()
        if not tokens:
            continue
        if len(tokens) != 4:
            field = COLUMNS[len(tokens)] if len(tokens) < 4 else None
            raise DataError(f"expected 4 fields, got {len(tokens)}", path=path, line=number, field=field)
        for position in (0, 2):
            try:
                int(tokens[position])
            except ValueError:
                raise DataError(
                    f"{tokens[position]!r} is not an integer", path=path, line=number, field=COLUMNS[position]
                ) from None
        if tokens[3] not in letters:
            raise DataError(f"unknown region label letter {tokens[3]!r}", path=path, line=number, field="label")
        rows.append((int(tokens[0]), tokens[1], int(tokens[2]), tokens[3]))
    frame = pd.DataFrame(rows, columns=list(COLUMNS))
    if frame["viewpoint"].duplicated().any():
        vp = frame.loc[frame["viewpoint"].duplicated(), "viewpoint"].iat[0]
        raise DataError(f"viewpoint {vp} listed twice", path=path, field="viewpoint")
    return frame.astype({"panorama_index": "int64", "region_index": "int64", "viewpoint": "str", "label": "str"})


def panorama_table_from_house(house: House) -> pd.DataFrame:
    """The panorama_to_region table derived from a house: region letter of each panorama's region."""
    pano = house.panoramas
    letters = house.regions["label"].to_numpy()
    region = pano["region"].to_numpy()
    label = ["-" if r < 0 else letters[r] for r in region]
    frame = pd.DataFrame(
        {"panorama_index": pano["index"], "viewpoint": pano["name"], "region_index": pano["region"], "label": label}
    )
    return frame.astype({"panorama_index": "int64", "region_index": "int64", "viewpoint": "str", "label": "str"})


def panorama_region_table(root: DataRoot | str | Path, scan: str) -> pd.DataFrame:
    """The mapping table of a scan: ``panorama_to_region.txt`` when present, else from its ``.house``."""
    root = root if isinstance(root, DataRoot) else DataRoot(Path(root))
    mapping_file = root.panorama_to_region_file(scan)
    if mapping_file.exists():
        return read_panorama_to_region(mapping_file)
    house_file = root.house_file(scan)
    if not house_file.exists():
        raise DataError(f"scan {scan}: neither panorama_to_region.txt nor a .house file", path=house_file)
    return panorama_table_from_house(read_house(house_file))


def panorama_to_region(root: DataRoot | str | Path, scan: str) -> dict[str, str]:
    """``viewpoint_id -> region label letter`` (what VNLA's metrics call the room)."""
    table = panorama_region_table(root, scan)
    return dict(zip(table["viewpoint"], table["label"]))


def panorama_to_region_index(root: DataRoot | str | Path, scan: str) -> dict[str, int]:
    """``viewpoint_id -> region index`` (R-block position, ``-1`` for none)."""
    table = panorama_region_table(root, scan)
    return dict(zip(table["viewpoint"], (int(r) for r in table["region_index"])))


def panorama_to_region_text(table: pd.DataFrame) -> str:
    """The text of ``panorama_to_region.txt`` for a mapping table."""
    return "".join(
        f"{int(p)} {v} {int(r)} {label}\n"
        for p, v, r, label in zip(table["panorama_index"], table["viewpoint"], table["region_index"], table["label"])
    )


def write_panorama_to_region(path: str | Path, source: House | pd.DataFrame) -> None:
    """Atomically write ``panorama_to_region.txt`` from a house or a mapping table."""
    table = panorama_table_from_house(source) if isinstance(source, House) else source
    write_text(path, panorama_to_region_text(table))
