"""From parsed ``.house`` files to region incidence (docs/reference/com.md §2 step 1-2)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vnla_tools.com.counting import Incidence, stack_incidences
from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import SPLITS, DataRoot
from vnla_tools.io.house import House, read_house
from vnla_tools.io.labels import accepted_objects, object_index_by_category_mapping, region_letters

HOUSE_SPLITS = (*SPLITS, "all")


def _references(values: np.ndarray, size: int, house: House, column: str, target: str) -> np.ndarray:
    bad = np.flatnonzero((values < -1) | (values >= size))
    if bad.size:
        k = int(bad[0])
        index = int(house.objects["index"].iat[k])
        raise DataError(
            f"house {house.name!r}: object {index} names {column} {values[k]} but the house has {size} {target}",
            field=column,
        )
    return values


@dataclass(frozen=True)
class TypeLookup:
    """How house labels map into the COM index space: category_mapping_index -> object type, letter -> room."""

    type_of_mapping: np.ndarray  # [max mapping index + 1] -> object type or -1
    room_of_letter: dict[str, int]
    n_types: int

    @classmethod
    def from_labels(cls) -> TypeLookup:
        by_mapping = object_index_by_category_mapping()
        table = np.full(max(by_mapping) + 1, -1, dtype=np.int64)
        table[list(by_mapping)] = list(by_mapping.values())
        letters = region_letters()
        return cls(table, {x: i for i, x in enumerate(letters)}, len(accepted_objects()))

    def types(self, mapping_indices: np.ndarray) -> np.ndarray:
        """Object type of each category_mapping_index, -1 where it is not an accepted object."""
        inside = (mapping_indices >= 0) & (mapping_indices < len(self.type_of_mapping))
        return np.where(inside, self.type_of_mapping[np.where(inside, mapping_indices, 0)], -1)


def house_incidence(house: House, region_minus_one: str = "skip", lookup: TypeLookup | None = None) -> Incidence:
    """Boolean region x object-type incidence of one house, rooms as COM letter indices.

    An object counts for accepted type ``o`` when its category's ``category_mapping_index`` is
    ``o``'s; other categories are ignored. Objects with region or category ``-1`` are skipped, or
    with ``region_minus_one="wrap"`` take the last region/category (the original parser's quirk).
    """
    if region_minus_one not in ("skip", "wrap"):
        raise DataError(
            f"unknown region_minus_one {region_minus_one!r} (expected skip or wrap)", field="region_minus_one"
        )
    lookup = lookup if lookup is not None else TypeLookup.from_labels()
    rooms = np.array([lookup.room_of_letter[x] for x in house.regions["label"].tolist()], dtype=np.int64)
    category_type = lookup.types(house.categories["category_mapping_index"].to_numpy(np.int64))
    n_regions, n_categories = len(rooms), len(category_type)
    region = _references(house.objects["region"].to_numpy(np.int64), n_regions, house, "region", "regions")
    category = _references(house.objects["category"].to_numpy(np.int64), n_categories, house, "category", "categories")
    if region_minus_one == "wrap":
        region = np.where(region == -1, n_regions - 1, region)
        category = np.where(category == -1, n_categories - 1, category)
    keep = (region >= 0) & (category >= 0)
    types = category_type[category[keep]]
    accepted = types >= 0
    objects = np.zeros((n_regions, lookup.n_types), dtype=bool)
    objects[region[keep][accepted], types[accepted]] = True
    return Incidence(objects=objects, rooms=rooms, houses=np.zeros(n_regions, dtype=np.int64))


def houses_incidence(houses: Sequence[House], region_minus_one: str = "skip") -> Incidence:
    """Incidence of all regions of ``houses``, stacked in input order."""
    lookup = TypeLookup.from_labels()
    return stack_incidences([house_incidence(h, region_minus_one, lookup) for h in houses], lookup.n_types)


def split_house_scans(root: DataRoot, split: str) -> list[str]:
    """Scans whose houses are counted: a split's list, or every scan of the root for ``all``."""
    if split not in HOUSE_SPLITS:
        raise DataError(f"unknown split {split!r} (expected one of {', '.join(HOUSE_SPLITS)})", field="split")
    return root.scans() if split == "all" else root.split_scans(split)


def read_houses(root: DataRoot, scans: Sequence[str]) -> list[tuple[Path, House]]:
    """Read each scan's ``.house`` file (a missing or malformed file raises :class:`DataError`)."""
    return [(root.house_file(scan), read_house(root.house_file(scan))) for scan in scans]
