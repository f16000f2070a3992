"""Fast text of task lists, byte-identical to ``json.dumps(items, indent=4, sort_keys=True) + "\\n"``.

With ``indent`` set, the standard library falls back to its pure-Python encoder, which takes
minutes on a multi-priority training file (tens of millions of action integers). Here every
action triple's indented text is cached per nesting level and lists of strings are joined
directly; everything else goes through :func:`json.dumps` itself.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from json.encoder import encode_basestring_ascii
from typing import IO, Any

INDENT = "    "


class Trajectory(list):
    """A list of action triples that remembers the cached teacher legs it concatenates.

    It is an ordinary list to every reader; :class:`TaskEncoder` encodes each shared leg once.
    """

    __slots__ = ("legs",)

    def __init__(self, legs: Iterable[list] = ()) -> None:
        super().__init__()
        self.legs = tuple(legs)
        for leg in self.legs:
            self.extend(leg)


class TaskEncoder:
    """Encodes task lists; caches the text of short integer lists (action triples) per nesting level."""

    def __init__(self) -> None:
        self._cache: dict[int, dict[str, str]] = {}
        self._legs: dict[tuple[int, int], tuple[list, str]] = {}

    def dumps(self, items: list[Any]) -> str:
        return self._value(items, 0) + "\n"

    def _value(self, value: Any, level: int) -> str:
        if type(value) is dict:
            if not value:
                return "{}"
            inner = "\n" + INDENT * (level + 1)
            parts = [encode_basestring_ascii(k) + ": " + self._value(value[k], level + 1) for k in sorted(value)]
            return "{" + inner + ("," + inner).join(parts) + "\n" + INDENT * level + "}"
        if type(value) is list or type(value) is Trajectory:
            if not value:
                return "[]"
            inner = "\n" + INDENT * (level + 1)
            if type(value) is Trajectory and value.legs and all(value.legs) and sum(map(len, value.legs)) == len(value):
                parts = [self._leg_text(leg, level + 1) for leg in value.legs]
                return "[" + inner + ("," + inner).join(parts) + "\n" + INDENT * level + "]"
            first = value[0]
            if type(first) is str and all(type(v) is str for v in value):
                parts = [encode_basestring_ascii(v) for v in value]
            elif type(first) is list and first and type(first[0]) is int:
                parts = self._int_rows(value, level + 1)
            else:
                parts = [self._value(v, level + 1) for v in value]
            return "[" + inner + ("," + inner).join(parts) + "\n" + INDENT * level + "]"
        kind = type(value)
        if kind is str:
            return encode_basestring_ascii(value)
        if kind is int:
            return int.__repr__(value)
        return json.dumps(value)

    def _leg_text(self, leg: list, level: int) -> str:
        """Text of a leg's rows joined at ``level``, cached per leg object (kept alive by the cache)."""
        key = (id(leg), level)
        entry = self._legs.get(key)
        if entry is None or entry[0] is not leg:
            entry = self._legs[key] = (leg, ("," + "\n" + INDENT * level).join(self._int_rows(leg, level)))
        return entry[1]

    def _int_rows(self, rows: list, level: int) -> list[str]:
        """Texts of the rows of a list whose rows are (mostly) short lists, e.g. action triples.

        Rows of up to 4 entries are cached by ``str(row)``, which tells ``1``, ``1.0`` and ``True``
        apart (a tuple key would not).
        """
        cache = self._cache.setdefault(level, {})
        parts = []
        for row in rows:
            if type(row) is list and len(row) <= 4:
                key = str(row)
                text = cache.get(key)
                if text is None:
                    text = cache[key] = self._value(row, level)
                parts.append(text)
            else:
                parts.append(self._value(row, level))
        return parts


def dumps_tasks(items: list[Any]) -> str:
    """Deterministic task-file text (sorted keys, indent 4, trailing newline)."""
    return TaskEncoder().dumps(items)


ID_KEY = "instr_id"
_ID_LINE = "\n" + INDENT * 2 + f'"{ID_KEY}": ' + "{}"  # then "," or the closing line: 0 is one digit


def item_text(encoder: TaskEncoder, task: dict) -> str:
    """Text of one task as an element of a task list, its ``instr_id`` left as a placeholder 0."""
    if task.get(ID_KEY, 0) != 0:
        raise ValueError("item_text expects instr_id 0 (the placeholder), or no instr_id")
    return encoder._value({**task, ID_KEY: 0}, 1)


def write_task_texts(handle: IO[str], texts: Iterable[str]) -> int:
    """Write item texts as a task list, numbering ``instr_id`` 1..N; same bytes as :func:`dumps_tasks`."""
    placeholder = _ID_LINE.format(0)
    count = 0
    handle.write("[")
    for text in texts:
        count += 1
        handle.write(("\n" if count == 1 else ",\n") + INDENT + text.replace(placeholder, _ID_LINE.format(count), 1))
    handle.write("\n]\n" if count else "]\n")
    return count
