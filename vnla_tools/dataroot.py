"""Which data root a command uses: ``--data``, ``$VNLA_DATA_DIR``, ``$PT_DATA_DIR``, ``./data``, else the default.

This sits above the world generator (the embedded default world is generated on first use) and
below every stage that reads a data root; the layout inside a root is :class:`vnla_tools.io.dataroot.DataRoot`.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from pathlib import Path

from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot, default_cache_dir

ENV_VARS = ("VNLA_DATA_DIR", "PT_DATA_DIR")
LOCAL_ROOT = Path("data")


def _given(data: str | Path | None) -> DataRoot | None:
    """The root named by the flag, else by the first set environment variable (must exist)."""
    for candidate in (data, *(os.environ.get(name) for name in ENV_VARS)):
        if candidate:
            path = Path(candidate)
            if not path.is_dir():
                raise DataError("data root does not exist", path=path)
            return DataRoot(path)
    return None


def resolve_data_root(data: str | Path | None = None, announce: bool = True) -> DataRoot:
    """Find the data root: ``--data``, ``$VNLA_DATA_DIR``, ``$PT_DATA_DIR``, ``./data``, else the embedded default.

    The embedded default world is generated once into the cache folder and reused.
    """
    given = _given(data)
    if given is not None:
        return given
    if LOCAL_ROOT.is_dir():
        return DataRoot(LOCAL_ROOT)
    from vnla_tools.world.default import ensure_default_world

    path = ensure_default_world(default_cache_dir(), announce=announce)
    if announce:
        print(f"vnla: using the embedded default world at {path}", file=sys.stderr)
    return DataRoot(path)


def run_data_root(data: str | Path | None, recorded: Iterable[Path]) -> DataRoot | None:
    """The data root of an existing run (``vnla report``): the same order as :func:`resolve_data_root`, with the
    roots the run recorded (config, manifest) between the flag and the environment, and no world generated.

    Only a folder with a ``connectivity/`` folder counts; None when no candidate has one.
    """
    candidates: list[Path] = [Path(data)] if data else []
    candidates += list(recorded)
    candidates += [Path(value) for value in (os.environ.get(name) for name in ENV_VARS) if value]
    candidates.append(LOCAL_ROOT)
    for candidate in candidates:
        if (candidate / "connectivity").is_dir():
            return DataRoot(candidate)
    return None
