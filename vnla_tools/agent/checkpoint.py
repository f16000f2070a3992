"""Model construction and checkpoint files (atomic writes; a torn file is never left as ``last.pt``)."""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import torch

from vnla_tools.agent.com_module import build_com_module
from vnla_tools.agent.config import AgentConfig
from vnla_tools.agent.model import VNLAModel, init_parameters
from vnla_tools.errors import DataError
from vnla_tools.io.atomic import atomic_output
from vnla_tools.io.dataroot import DataRoot


def build_model(
    config: AgentConfig, vocab_size: int, seed: int, device: torch.device, root: DataRoot | None = None
) -> VNLAModel:
    """The model with weights drawn from a generator seeded by ``seed``; ``root`` supplies the COM matrix (com_module)."""
    com = build_com_module(config.com.settings, config.model.img_feature_size, config.model.dropout_ratio, root)
    model = VNLAModel(config, vocab_size, com)
    init_parameters(model, torch.Generator().manual_seed(seed))
    return model.to(device)


def save_checkpoint(state: dict[str, Any], path: Path) -> None:
    """torch.save through a temporary file and an atomic rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.BytesIO()
    torch.save(state, buffer)
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as handle:
            handle.write(buffer.getvalue())
            handle.flush()
            os.fsync(handle.fileno())


def load_checkpoint(path: Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    if not path.exists():
        raise DataError("checkpoint not found", path=path)
    try:
        return torch.load(path, map_location=device, weights_only=False)
    except Exception as exc:  # a torn or foreign file
        raise DataError(f"unreadable checkpoint ({type(exc).__name__}: {exc})", path=path) from None
