"""Output locations checked before any work: one located error instead of a traceback at the end."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

from vnla_tools.errors import DataError


def _nearest_existing(path: Path) -> Path:
    current = path
    while not current.exists() and current.parent != current:
        current = current.parent
    return current


def check_output_dir(path: str | Path, what: str = "output folder") -> Path:
    """Raise DataError unless ``path`` is, or can be created as, a folder this process can write into.

    Nothing is created: a probe file is made and removed in the nearest existing ancestor.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise DataError(f"cannot write the {what}: it is a file, not a folder", path=path)
    base = _nearest_existing(path)
    if not base.is_dir():
        raise DataError(f"cannot write the {what}: {base} is a file, not a folder", path=path)
    try:
        fd, probe = tempfile.mkstemp(prefix=".vnla-probe.", suffix=".tmp", dir=base)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        if base.resolve() != path.resolve():
            reason = f"cannot create {path.name!r} in {base}: {reason}"
        raise DataError(f"cannot write the {what}: {reason}", path=path) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)
    return path


def check_output_file(path: str | Path, what: str = "output file") -> Path:
    """Raise DataError unless ``path`` can be written as a file (not a folder; its folder writable)."""
    path = Path(path)
    if path.is_dir():
        raise DataError(f"cannot write the {what}: it is a folder", path=path)
    check_output_dir(path.parent, what=f"folder of the {what}")
    return path


def os_error_message(exc: OSError) -> str:
    """One line for an OSError that escaped the checks: the path and the system's reason."""
    where = exc.filename if exc.filename is not None else None
    reason = exc.strerror or str(exc)
    return f"{where}: {reason}" if where else reason
