"""The synthetic world's priors (``data_specs/world_priors.json``) as arrays indexed by label and letter."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import data_specs
from vnla_tools.errors import DataError
from vnla_tools.io.jsonfile import read_json
from vnla_tools.io.labels import accepted_objects, region_letters

PRIORS_FILE = Path(data_specs.__file__).parent / "world_priors.json"


@dataclass(frozen=True)
class LevelProgram:
    """Rooms of one kind of level: letters always present, then optional letters by weight up to a maximum."""

    required: tuple[str, ...]
    optional_letters: tuple[str, ...]
    optional_weights: np.ndarray  # [k] float
    optional_max: np.ndarray  # [k] int, most rooms of that letter on the level (required ones included)


@dataclass(frozen=True)
class WorldPriors:
    """Everything the generator draws from, checked against the label tables."""

    house: dict[str, Any]
    room_area: dict[str, tuple[float, float]]
    programs: dict[str, LevelProgram]
    labels: list[str]
    letters: list[str]
    presence: np.ndarray  # [289, 31] probability that a room of letter r holds label l
    extra: np.ndarray  # [289, 31] mean number of extra instances (Poisson) when present
    height_range: np.ndarray  # [289, 2] centre height above the floor, metres
    size_range: np.ndarray  # [289, 2] half-extent range, metres

    def letter_index(self, letter: str) -> int:
        return self.letters.index(letter)


def _program(spec: dict[str, Any], letters: list[str], where: str) -> LevelProgram:
    optional = spec.get("optional", {})
    for letter in list(spec.get("required", [])) + list(optional):
        if letter not in letters:
            raise DataError(f"unknown region letter {letter!r}", path=PRIORS_FILE, field=where)
    names = tuple(optional)
    return LevelProgram(
        required=tuple(spec.get("required", [])),
        optional_letters=names,
        optional_weights=np.array([float(optional[n][0]) for n in names]),
        optional_max=np.array([int(optional[n][1]) for n in names]),
    )


def load_priors(path: Path = PRIORS_FILE) -> WorldPriors:
    """Read and check the priors: every label known, every accepted label reachable from some room."""
    spec = read_json(path, "world priors file")
    labels = accepted_objects()
    letters = region_letters()
    label_ix = {name: i for i, name in enumerate(labels)}
    letter_ix = {name: i for i, name in enumerate(letters)}
    heights = spec["heights_m"]
    sizes = spec["sizes_m"]
    miss = np.ones((len(labels), len(letters)))
    extra = np.zeros((len(labels), len(letters)))
    height_range = np.full((len(labels), 2), np.nan)
    size_range = np.full((len(labels), 2), np.nan)
    for g, group in enumerate(spec["object_groups"]):
        where = f"object_groups[{g}]"
        room_w = np.zeros(len(letters))
        for letter, weight in group["rooms"].items():
            if letter not in letter_ix:
                raise DataError(f"unknown region letter {letter!r}", path=path, field=where)
            room_w[letter_ix[letter]] = float(weight)
        chance = float(group["presence"]) * room_w
        for name in group["labels"]:
            if name not in label_ix:
                raise DataError(f"unknown object label {name!r}", path=path, field=where)
            i = label_ix[name]
            miss[i] *= 1.0 - chance
            extra[i] = np.maximum(extra[i], np.where(chance > 0, float(group["extra"]), 0.0))
            if np.isnan(height_range[i, 0]):
                height_range[i] = heights[group["height"]]
                size_range[i] = sizes[group["size"]]
    for name, (height, size) in spec.get("label_placement", {}).items():
        if name not in label_ix:
            raise DataError(f"unknown object label {name!r}", path=path, field="label_placement")
        height_range[label_ix[name]] = heights[height]
        size_range[label_ix[name]] = sizes[size]
    presence = 1.0 - miss
    unreachable = [labels[i] for i in np.flatnonzero(presence.max(axis=1) <= 0)]
    if unreachable:
        raise DataError(f"labels in no room: {', '.join(unreachable)}", path=path, field="object_groups")
    programs = {name: _program(p, letters, f"levels.{name}") for name, p in spec["levels"].items()}
    room_area = {letter: (float(r["area"][0]), float(r["area"][1])) for letter, r in spec["rooms"].items()}
    for program in programs.values():
        for letter in program.required + program.optional_letters:
            if letter not in room_area:
                raise DataError(f"no area range for room letter {letter!r}", path=path, field="rooms")
    return WorldPriors(
        house=spec["house"],
        room_area=room_area,
        programs=programs,
        labels=labels,
        letters=letters,
        presence=presence,
        extra=extra,
        height_range=height_range,
        size_range=size_range,
    )
