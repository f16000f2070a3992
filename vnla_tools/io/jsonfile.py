"""Reading a JSON file with the toolkit's one-line errors (file, line)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from vnla_tools.errors import DataError


def read_json(path: str | Path, what: str) -> Any:
    """The parsed content of ``path``; a missing file, bad UTF-8 or bad JSON is a :class:`DataError`.

    ``what`` names the file in the "not found" message (``"task file"`` -> "task file not found").
    """
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DataError(f"{what} not found", path=path) from None
    except UnicodeDecodeError:
        raise DataError(f"{what} is not UTF-8 text", path=path) from None
    except json.JSONDecodeError as exc:
        raise DataError(f"invalid JSON: {exc.msg}", path=path, line=exc.lineno, column=exc.colno) from None


def read_json_object(path: str | Path, what: str) -> dict[str, Any]:
    """:func:`read_json` for a file that must hold a JSON object."""
    value = read_json(path, what)
    if not isinstance(value, dict):
        raise DataError("expected a JSON object", path=path)
    return value
