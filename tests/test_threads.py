"""The thread policy: no command leaves torch or a BLAS/OpenMP pool above what ``--threads`` asks for."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from vnla_tools.errors import DataError
from vnla_tools.threads import POOL_ENV_VARS, resolve_threads

REPO = Path(__file__).resolve().parents[1]

# Runs one CLI command in a fresh interpreter, then prints the largest thread count of every pool it loaded.
PROBE = """
import json, sys
import numpy, scipy.linalg  # load the BLAS/OpenMP libraries before the command, as a library user would
from cli import vnla
from vnla_tools.threads import current_threads
vnla.main(sys.argv[1:], standalone_mode=False)
print("THREADS=" + json.dumps(current_threads()))
"""


def _threads_after(args: list[str], env_extra: dict[str, str] | None = None) -> dict[str, int]:
    env = {k: v for k, v in os.environ.items() if k not in POOL_ENV_VARS and k != "VNLA_THREADS"}
    env.update(env_extra or {})
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    line = [x for x in done.stdout.splitlines() if x.startswith("THREADS=")][-1]
    return json.loads(line.removeprefix("THREADS="))


def _assert_at_most(counts: dict[str, int], limit: int) -> None:
    for api in ("torch", "torch_interop", "blas", "openmp"):
        assert counts.get(api, 0) <= limit, counts


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tests.agent_world import make_tiny_root

    return make_tiny_root(tmp_path_factory.mktemp("threads") / "root").path


@pytest.mark.parametrize("threads", [1, 2])
def test_evaluate_leaves_no_pool_above_threads(tiny_root: Path, tmp_path: Path, threads: int) -> None:
    root = tiny_root
    counts = _threads_after(
        [
            "evaluate",
            "--data",
            str(root),
            "--policy",
            "random-walk",
            "--seeds",
            "1",
            "--out",
            str(tmp_path / "eval"),
            "--threads",
            str(threads),
        ]
    )
    _assert_at_most(counts, threads)
    assert counts["torch"] == threads


def test_default_is_one_thread_everywhere(tmp_path: Path) -> None:
    counts = _threads_after(["make-world", "--out", str(tmp_path / "w"), "--houses", "3", "--feature-dim", "8"])
    _assert_at_most(counts, 1)


def test_environment_overrides_default(tiny_root: Path, tmp_path: Path) -> None:
    counts = _threads_after(
        [
            "evaluate",
            "--data",
            str(tiny_root),
            "--policy",
            "random-walk",
            "--seeds",
            "1",
            "--out",
            str(tmp_path / "eval"),
        ],
        {"VNLA_THREADS": "2"},
    )
    assert counts["torch"] == 2
    _assert_at_most(counts, 2)


def test_resolution_order() -> None:
    assert resolve_threads(None, {}) == 1
    assert resolve_threads(None, {"OMP_NUM_THREADS": "3"}) == 3
    assert resolve_threads(None, {"OMP_NUM_THREADS": "3", "VNLA_THREADS": "2"}) == 2
    assert resolve_threads(4, {"VNLA_THREADS": "2"}) == 4
    with pytest.raises(DataError, match="VNLA_THREADS"):
        resolve_threads(None, {"VNLA_THREADS": "many"})
    with pytest.raises(DataError, match="at least 1"):
        resolve_threads(0, {})
