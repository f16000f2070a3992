"""The embedded default world: generated once into the cache folder when no data root is found, reused after."""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
from pathlib import Path

from vnla_tools import __version__
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.tasks.original import generate_original_tasks
from vnla_tools.world.make import make_world
from vnla_tools.world.priors import PRIORS_FILE

DEFAULT_WORLD_VERSION = "3"  # bump when the generator changes what it writes
DEFAULT_HOUSES = 36  # 25 train / 4 val / 7 test scans
DEFAULT_SEED = 0
DEFAULT_FEATURE_DIM = 2048


def default_world_path(cache_dir: Path) -> Path:
    """Where the default world lives inside ``cache_dir``: named by tool version, generator version and priors."""
    priors = hashlib.sha256(PRIORS_FILE.read_bytes()).hexdigest()[:8]
    return Path(cache_dir) / f"default_world_{__version__}-{DEFAULT_WORLD_VERSION}-{priors}"


def ensure_default_world(cache_dir: Path, announce: bool = True) -> Path:
    """The default world's data root, generating it first (into a temp folder renamed into place) if absent.

    The world comes with its original AskNav and NoRoom task files (``vnla gen-tasks`` defaults), so
    every later stage (gen-mp, train, evaluate) runs on it with no further step.
    """
    target = default_world_path(cache_dir)
    if (target / "world_manifest.json").exists():
        return target
    if announce:
        print(
            f"vnla: generating the embedded default world ({DEFAULT_HOUSES} houses) into {target} ...", file=sys.stderr
        )
    start = time.perf_counter()
    staging = target.with_name(f"{target.name}.{os.getpid()}.partial")
    make_world(staging, houses=DEFAULT_HOUSES, seed=DEFAULT_SEED, feature_dim=DEFAULT_FEATURE_DIM, overwrite=True)
    generate_original_tasks(DataRoot(staging), seed=DEFAULT_SEED, progress=False)
    try:
        os.replace(staging, target)
    except OSError:
        if not (target / "world_manifest.json").exists():
            raise
        # Another process finished first; its world is identical (same seed), keep it.
        shutil.rmtree(staging, ignore_errors=True)
    if announce:
        print(f"vnla: default world ready in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    return target
