"""Fault injection: gen-mp, build-com, train and evaluate killed (SIGKILL) at seeded random moments, then
run again: the output equals an uninterrupted run's and no temporary file is left."""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from agent_world import make_tiny_root, write_tiny_config

from vnla_tools.agent.checkpoint import load_checkpoint

REPO = Path(__file__).resolve().parents[1]
KILL_SEEDS = (1, 2)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inject")
    root = make_tiny_root(folder / "world")
    config_file = write_tiny_config(folder)
    return root.path, config_file


def command(name: str, root: Path, config: Path, out: Path) -> list[str]:
    args = {
        "gen-mp": [
            "gen-mp",
            "--data",
            root,
            "--type",
            "explicit",
            "--per-house-cap",
            "40",
            "--eval-size",
            "10",
            "--out",
            out,
        ],
        "build-com": ["build-com", "--data", root, "--variant", "ro", "--out", out / "ro_pmi"],
        "train": ["train", "--data", root, "--config", config, "--out", out, "--iters", "6"],
        "evaluate": [
            "evaluate",
            "--data",
            root,
            "--config",
            config,
            "--policy",
            "teacher",
            "--seeds",
            "2",
            "--out",
            out,
        ],
    }[name]
    return [sys.executable, "-m", "cli", *map(str, args)]


def rerun_command(name: str, root: Path, config: Path, out: Path) -> list[str]:
    cmd = command(name, root, config, out)
    if name == "train" and (out / "checkpoints" / "last.pt").exists():
        return cmd + ["--resume"]
    return cmd


def outcome(name: str, out: Path) -> dict[str, object]:
    """What must equal between runs: every byte, except wall-clock fields and the checkpoint's pickling."""
    files = {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    if name == "train":
        state = load_checkpoint(out / "checkpoints" / "last.pt")
        files = {k: v for k, v in files.items() if not k.startswith("checkpoints/")}
        lines = files.pop("metrics.csv").decode().splitlines()
        files["metrics.csv"] = [line.split(",")[:1] + line.split(",")[2:] for line in lines]  # minus elapsed_s
        files["weights"] = {k: v.tolist() for k, v in state["model"].items()}
        files["iteration"] = (state["iteration"], state.get("finished"))
    if name == "evaluate":
        metrics = json.loads(files.pop("metrics.json"))
        metrics.pop("wall_s")
        files["metrics.json"] = metrics
    return files


def run(cmd: list[str]) -> float:
    start = time.perf_counter()
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    return time.perf_counter() - start


@pytest.mark.parametrize("name", ["gen-mp", "build-com", "train", "evaluate"])
def test_killed_then_rerun_equals_an_uninterrupted_run(tiny, tmp_path, name):
    root, config = tiny
    before = {p: p.stat().st_mtime_ns for p in root.rglob("*")}
    straight = tmp_path / "straight"
    duration = run(command(name, root, config, straight))
    expected = outcome(name, straight)
    killed = 0
    for seed in KILL_SEEDS:
        out = tmp_path / f"killed{seed}"
        proc = subprocess.Popen(
            command(name, root, config, out), cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        try:
            proc.wait(timeout=random.Random(seed).uniform(0.5, 0.97) * duration)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            killed += 1
        run(rerun_command(name, root, config, out))
        assert outcome(name, out) == expected
        assert not [p for p in out.rglob("*.tmp")], "temporaries left behind"
    assert killed, "every run ended before its kill"
    assert {p: p.stat().st_mtime_ns for p in root.rglob("*")} == before  # the data root is only read
