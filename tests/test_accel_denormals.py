"""Training and evaluation flush subnormal floats to zero (agent/accel.py ``flush_denormals``)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch

from vnla_tools.agent.accel import flush_denormals

SUBNORMAL = 1e-39  # below float32's smallest normal number, 1.18e-38


@pytest.fixture
def keep_denormals() -> Iterator[None]:
    torch.set_flush_denormal(False)
    yield
    torch.set_flush_denormal(False)


def _product() -> float:
    return (torch.tensor([SUBNORMAL], dtype=torch.float32) * 1.0).item()


def test_flush_denormals_zeroes_subnormal_results(keep_denormals: None) -> None:
    assert _product() != 0.0  # kept by default
    flush_denormals()
    assert _product() == 0.0
    assert (torch.tensor([1e-37], dtype=torch.float32) * 1.0).item() != 0.0  # normal numbers untouched
