"""Training and evaluation flush subnormal floats to zero (agent/accel.py ``flushed_denormals``)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vnla_tools.agent.accel import flushed_denormals

SUBNORMAL = 1e-39  # below float32's smallest normal number, 1.18e-38


def _product() -> float:
    return (torch.tensor([SUBNORMAL], dtype=torch.float32) * 1.0).item()


def test_subnormals_flushed_inside_and_restored_after() -> None:
    assert _product() != 0.0  # kept by default
    with flushed_denormals():
        assert _product() == 0.0
        assert (torch.tensor([1e-37], dtype=torch.float32) * 1.0).item() != 0.0  # normal numbers untouched
        with flushed_denormals():
            pass
        assert _product() == 0.0  # an inner use restores the outer mode
    assert _product() != 0.0  # the process is left as it was (other code, e.g. hypothesis, needs subnormals)


def test_training_and_evaluation_run_flushed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from agent_world import make_tiny_root, write_tiny_config

    from vnla_tools.agent import evaluator
    from vnla_tools.agent.config import load_config
    from vnla_tools.agent.trainer import train

    root = make_tiny_root(tmp_path / "root")
    config = load_config(write_tiny_config(tmp_path), {"n_iters": 2, "log_every": 1, "save_every": 2})
    seen: list[float] = []
    train(config, root, tmp_path / "run", progress=False, on_log=lambda row: seen.append(_product()))
    assert seen and all(value == 0.0 for value in seen)

    class Stop(Exception):
        pass

    def record(*args: object, **kwargs: object) -> None:
        seen.append(_product())
        raise Stop

    monkeypatch.setattr(evaluator, "AgentData", record)
    with pytest.raises(Stop):
        evaluator.evaluate(root, config, split="test_seen", policy="teacher", out_dir=tmp_path / "eval")
    assert seen[-1] == 0.0
    assert _product() != 0.0
