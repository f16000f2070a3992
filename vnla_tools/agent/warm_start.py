"""Warm start (``init_from``): begin a training from another run's weights wherever they fit.

Used to start a COM or multi-priority agent from a trained AskNav agent. Every parameter of the
new model that the source checkpoint also has is copied entry by entry, with each axis matched by
what its entries mean rather than by position:

- the word-embedding rows by token (the two runs' vocabularies differ: words only one side has keep
  the new model's initial rows);
- the navigation head's rows, and the navigation-softmax columns of the ask head's input, by agent
  action (a multi-priority head's ``<first_goal>`` class is new and keeps its initial weights);
- the navigation-action embedding rows by action id;
- the decoder LSTM's input columns in their order (navigation embedding, ask embedding, image
  feature, then the COM module's output, which is new for a COM agent); input columns new to the
  model start at **zero**, so the warm-started model first computes exactly what its source did
  and learns to use the new input from there;
- any other axis of equal length one to one.

Parameters the source lacks (the COM module) keep their initialisation. The optimizer, iteration
and generators are not taken: the new run starts at iteration 0 with its own seed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from vnla_tools.agent.checkpoint import load_checkpoint
from vnla_tools.agent.config import AgentConfig
from vnla_tools.agent.data import file_sha256
from vnla_tools.agent.model import VNLAModel
from vnla_tools.errors import DataError

CHECKPOINT_ORDER = ("best_combined.pt", "last.pt")  # which checkpoint of a run folder warm-starts
NEW_INPUTS_AT_ZERO = "lstm.weight_ih"  # its columns new to the model (the COM output) start at zero


def source_checkpoint(source: Path) -> Path:
    """The checkpoint file named by ``source``: a ``.pt`` file, or a run folder's best combined (else last)."""
    if source.is_file():
        return source
    for name in CHECKPOINT_ORDER:
        path = source / "checkpoints" / name
        if path.exists():
            return path
    raise DataError(f"init_from: no {' or '.join(CHECKPOINT_ORDER)} under checkpoints/", path=source, field="init_from")


def _class_map(new: list[int], old: list[int]) -> np.ndarray:
    """For each entry of ``new``, its position in ``old`` (-1 where ``old`` lacks it)."""
    return np.array([old.index(x) if x in old else -1 for x in new], dtype=np.int64)


def _axis_maps(
    name: str,
    new_shape: torch.Size,
    old_shape: torch.Size,
    new_cfg: AgentConfig,
    old_cfg: AgentConfig,
    token_map: np.ndarray,
) -> list[np.ndarray] | None:
    """Per axis, the source index of each new index (-1: keep the new value); None when they cannot match."""
    if len(new_shape) != len(old_shape):
        return None
    nav_map = _class_map(list(new_cfg.model.nav_classes), list(old_cfg.model.nav_classes))
    maps: list[np.ndarray] = []
    for axis, (n, o) in enumerate(zip(new_shape, old_shape)):
        if name == "encoder.embedding.weight" and axis == 0:
            maps.append(token_map)
        elif name.startswith("nav_head.") and axis == 0:
            maps.append(nav_map)
        elif name == "ask_head.0.weight" and axis == 1:
            maps.append(_ask_input_map(new_cfg, old_cfg, nav_map))
        elif n == o:
            maps.append(np.arange(n))
        elif name in ("nav_embedding.weight", "lstm.weight_ih") and axis == (
            0 if name == "nav_embedding.weight" else 1
        ):
            maps.append(np.where(np.arange(n) < o, np.arange(n), -1))  # leading entries keep their meaning
        else:
            return None
    return maps


def _ask_input_map(new_cfg: AgentConfig, old_cfg: AgentConfig, nav_map: np.ndarray) -> np.ndarray:
    """Ask-head input columns: [h_tilde, o, feature] one to one, nav softmax by class, budget embedding one to one."""
    lead = 2 * int(new_cfg.model.hidden_size) + int(new_cfg.model.img_feature_size)
    old_k = len(old_cfg.model.nav_classes)
    budget = np.arange(int(new_cfg.model.budget_embed_size)) + lead + old_k
    soft = np.where(nav_map >= 0, nav_map + lead, -1)
    return np.concatenate([np.arange(lead), soft, budget])


def warm_start(model: VNLAModel, config: AgentConfig, tokens: list[str], source: Path) -> dict[str, Any]:
    """Copy ``source``'s weights into ``model`` (see module docstring); returns the run-manifest entry."""
    path = source_checkpoint(Path(source))
    state = load_checkpoint(path)
    old_cfg, old_tokens = AgentConfig.from_dict(state["config"], path), list(state["vocab"])
    old_index = {t: i for i, t in enumerate(old_tokens)}
    token_map = np.array([old_index.get(t, -1) for t in tokens], dtype=np.int64)
    old_params = state["model"]
    copied, partial, kept = [], [], []
    with torch.no_grad():
        for name, param in model.state_dict().items():
            old = old_params.get(name)
            maps = None if old is None else _axis_maps(name, param.shape, old.shape, config, old_cfg, token_map)
            if maps is None:
                kept.append(name)
                continue
            if all(len(m) == s and (m == np.arange(s)).all() for m, s in zip(maps, old.shape)):
                param.copy_(old.to(param.dtype))
                copied.append(name)
                continue
            valid = [np.flatnonzero(m >= 0) for m in maps]
            if name == NEW_INPUTS_AT_ZERO:
                param[:, np.flatnonzero(maps[1] < 0)] = 0.0
            param[np.ix_(*valid)] = old[np.ix_(*[m[v] for m, v in zip(maps, valid)])].to(param.dtype)
            partial.append(name)
    if not copied and not partial:
        raise DataError("init_from: no parameter of the source fits this model", path=path, field="init_from")
    return {
        "init_from": {
            "checkpoint": str(path),
            "sha256": file_sha256(path),
            "iteration": int(state["iteration"]),
            "copied": len(copied),
            "partly_copied": partial,
            "kept_initial": kept,
            "shared_tokens": int((token_map >= 0).sum()),
            "tokens": len(tokens),
        }
    }
