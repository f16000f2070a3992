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
    """Encodes task lists; caches the text of small integer lists per nesting level."""

    def __init__(self) -> None:
        self._triples: dict[tuple, str] = {}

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
                parts = [self._ints(v, level + 1) for v in value]
            else:
                parts = [self._value(v, level + 1) for v in value]
            return "[" + inner + ("," + inner).join(parts) + "\n" + INDENT * level + "]"
        return json.dumps(value)

    def _ints(self, value: list, level: int) -> str:
        if type(value) is not list or len(value) > 4 or not all(type(v) is int for v in value):
            return self._value(value, level)
        key = (level, *value)
        text = self._triples.get(key)
        if text is None:
            text = self._value_plain(value, level)
            self._triples[key] = text
        return text

    def _value_plain(self, value: list, level: int) -> str:
        inner = "\n" + INDENT * (level + 1)
        return "[" + inner + ("," + inner).join(str(v) for v in value) + "\n" + INDENT * level + "]"


def dumps_tasks(items: list[Any]) -> str:
    """Deterministic task-file text (sorted keys, indent 4, trailing newline)."""
    return TaskEncoder().dumps(items)
