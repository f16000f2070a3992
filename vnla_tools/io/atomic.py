"""Atomic file output: write to a temporary sibling, rename on success, leave nothing on failure.

Temporary files are named ``.<target>.<host>-<pid>.<random>.tmp``. A writer that is killed cannot
remove its temporaries, so every atomic write first removes the temporaries in its folder whose
writer (same host, that process id) is no longer running; :func:`stale_temporaries` lists them
for ``vnla validate``. Folders created for a write that fails are removed again when empty.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import socket
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

_TEMP = re.compile(r"^\..+\.(?P<host>[A-Za-z0-9-]+)-(?P<pid>\d+)\.[A-Za-z0-9_]+\.tmp$")
_LEGACY_TEMP = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname())[:40] or "host"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def temp_tag() -> str:
    """``<host>-<pid>``: the part of this process's temporary names that tells whether their writer runs."""
    return f"{_host()}-{os.getpid()}"


def stale_temporaries(folder: str | Path) -> list[Path]:
    """Temporary files in ``folder`` left by a writer of this host that no longer runs (or of an older
    version of the toolkit, whose names carry no writer)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    host = _host()
    stale = []
    for path in sorted(folder.iterdir()):
        if not path.name.endswith(".tmp") or not path.is_file():
            continue
        found = _TEMP.match(path.name)
        if found is not None:
            if found["host"] == host and not _alive(int(found["pid"])):
                stale.append(path)
        elif _LEGACY_TEMP.match(path.name):
            stale.append(path)
    return stale


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Remove :func:`stale_temporaries` of ``folder``; returns what was removed."""
    removed = []
    for path in stale_temporaries(folder):
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
            removed.append(path)
    return removed


def make_dirs(folder: Path) -> list[Path]:
    """``mkdir -p``; returns the folders it created, outermost first."""
    missing = []
    current = folder
    while not current.exists():
        missing.append(current)
        if current.parent == current:
            break
        current = current.parent
    folder.mkdir(parents=True, exist_ok=True)
    return list(reversed(missing))


def remove_empty_dirs(created: Sequence[Path]) -> None:
    """Remove the folders of ``created`` (outermost first) that are empty, innermost first."""
    for folder in reversed(list(created)):
        with contextlib.suppress(OSError):
            folder.rmdir()


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on clean exit it replaces ``path``.

    On an exception the temporary file is removed and ``path`` is untouched.
    """
    with atomic_outputs([path]) as (tmp,):
        yield tmp


@contextlib.contextmanager
def atomic_outputs(paths: Sequence[str | Path]) -> Iterator[list[Path]]:
    """Like :func:`atomic_output` for several files that must appear together or not at all."""
    targets = [Path(p) for p in paths]
    temps: list[Path] = []
    created: list[Path] = []
    done = False
    tag = temp_tag()
    try:
        for target in targets:
            if not target.parent.exists():
                created += make_dirs(target.parent)
            else:
                remove_stale_temporaries(target.parent)
            fd, name = tempfile.mkstemp(prefix=f".{target.name}.{tag}.", suffix=".tmp", dir=target.parent)
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; outputs get the usual permissions
            os.close(fd)
            temps.append(Path(name))
        yield temps
        for tmp, target in zip(temps, targets):
            os.replace(tmp, target)
        done = True
    finally:
        for tmp in temps:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
        if not done:
            remove_empty_dirs(created)


def write_bytes(path: str | Path, data: bytes) -> None:
    """Atomically write ``data`` to ``path``."""
    with atomic_output(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | Path, text: str) -> None:
    """Atomically write ``text`` (UTF-8) to ``path``."""
    write_bytes(path, text.encode("utf-8"))


def dumps_json(obj: Any, indent: int | None = 4, sort_keys: bool = True) -> str:
    """Deterministic JSON text (sorted keys, fixed indent, trailing newline)."""
    return json.dumps(obj, indent=indent, sort_keys=sort_keys) + "\n"


def write_json(path: str | Path, obj: Any, indent: int | None = 4, sort_keys: bool = True) -> None:
    """Atomically write ``obj`` as deterministic JSON."""
    write_text(path, dumps_json(obj, indent=indent, sort_keys=sort_keys))
