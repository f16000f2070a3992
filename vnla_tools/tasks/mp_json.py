"""Fast text of task lists, byte-identical to ``json.dumps(items, indent=4, sort_keys=True) + "\\n"``.

With ``indent`` set, the standard library falls back to its pure-Python encoder, which takes
minutes on a multi-priority training file (tens of millions of action integers). Here every
action triple's indented text is cached per nesting level and lists of strings are joined
directly; everything else goes through :func:`json.dumps` itself.
"""

from __future__ import annotations

import json
from json.encoder import encode_basestring_ascii
from typing import Any

INDENT = "    "


class TaskEncoder:
    """Encodes task lists; caches the text of short integer lists (action triples) per nesting level."""

    def __init__(self) -> None:
        self._cache: dict[int, dict[tuple, str]] = {}

    def dumps(self, items: list[Any]) -> str:
        return self._value(items, 0) + "\n"

    def _value(self, value: Any, level: int) -> str:
        if type(value) is dict:
            if not value:
                return "{}"
            inner = "\n" + INDENT * (level + 1)
            parts = [encode_basestring_ascii(k) + ": " + self._value(value[k], level + 1) for k in sorted(value)]
            return "{" + inner + ("," + inner).join(parts) + "\n" + INDENT * level + "}"
        if type(value) is list:
            if not value:
                return "[]"
            inner = "\n" + INDENT * (level + 1)
            first = value[0]
            if type(first) is str and all(type(v) is str for v in value):
                parts = [encode_basestring_ascii(v) for v in value]
            elif type(first) is list and first and type(first[0]) is int:
                parts = self._int_rows(value, level + 1)
            else:
                parts = [self._value(v, level + 1) for v in value]
            return "[" + inner + ("," + inner).join(parts) + "\n" + INDENT * level + "]"
        return json.dumps(value)

    def _int_rows(self, rows: list, level: int) -> list[str]:
        """Texts of the rows of a list whose rows are (mostly) short lists of ints, cached."""
        cache = self._cache.setdefault(level, {})
        parts = []
        inner = "\n" + INDENT * (level + 1)
        close = "\n" + INDENT * level + "]"
        for row in rows:
            if type(row) is list and 0 < len(row) <= 4 and all(type(x) is int for x in row):
                key = tuple(row)
                text = cache.get(key)
                if text is None:
                    text = cache[key] = "[" + inner + ("," + inner).join(map(str, row)) + close
                parts.append(text)
            else:
                parts.append(self._value(row, level))
        return parts


def dumps_tasks(items: list[Any]) -> str:
    """Deterministic task-file text (sorted keys, indent 4, trailing newline)."""
    return TaskEncoder().dumps(items)
