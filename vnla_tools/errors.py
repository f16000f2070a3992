"""The one error type every reader and command raises for bad input."""

from __future__ import annotations

from pathlib import Path


class DataError(Exception):
    """Bad input data: names the file, and where known the line and column (1-based) and field."""

    def __init__(
        self,
        message: str,
        path: str | Path | None = None,
        line: int | None = None,
        field: str | None = None,
        column: int | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else str(path)
        self.line = line
        self.column = column
        self.field = field
        super().__init__(str(self))

    def __str__(self) -> str:
        where = []
        place = "" if self.line is None else f"{self.line}" if self.column is None else f"{self.line}:{self.column}"
        if self.path is not None:
            where.append(f"{self.path}:{place}" if place else self.path)
        elif place:
            where.append(f"line {place}")
        if self.field is not None:
            where.append(f"field '{self.field}'")
        prefix = ", ".join(where)
        return f"{prefix}: {self.message}" if prefix else self.message


class Interrupted(Exception):
    """A command stopped on a signal after saving its state; the message says how to continue."""
