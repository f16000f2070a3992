"""Warm start (``init_from``): weights copied by meaning (token, action, input block), the rest kept."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vnla_tools.agent.checkpoint import build_model, save_checkpoint
from vnla_tools.agent.config import load_config
from vnla_tools.agent.warm_start import warm_start
from vnla_tools.errors import DataError

SIZES = dict(
    img_feature_size=8,
    word_embed_size=6,
    hidden_size=10,
    ask_hidden_size=7,
    nav_embed_size=4,
    ask_embed_size=3,
    budget_embed_size=3,
    coverage_size=5,
)


def _source(tmp_path: Path, tokens: list[str]) -> tuple[Path, dict, dict]:
    config = load_config("verbal_hard", SIZES)
    model = build_model(config, len(tokens), 1, torch.device("cpu"))
    state = {"model": model.state_dict(), "config": config.to_dict(), "vocab": tokens, "iteration": 7}
    path = tmp_path / "run" / "checkpoints" / "last.pt"
    save_checkpoint(state, path)
    return tmp_path / "run", config, state["model"]


def test_multipriority_model_starts_from_asknav_weights(tmp_path: Path) -> None:
    old_tokens = ["<PAD>", "<UNK>", "<EOS>", "find", "sofa", "kitchen"]
    new_tokens = ["<PAD>", "<UNK>", "<EOS>", "kitchen", "then", "find"]
    run, old_cfg, old = _source(tmp_path, old_tokens)
    config = load_config("verbal_hard", dict(SIZES, nav_classes=[0, 1, 2, 3, 4, 5, 8]))
    model = build_model(config, len(new_tokens), 2, torch.device("cpu"))
    before = {k: v.clone() for k, v in model.state_dict().items()}
    entry = warm_start(model, config, new_tokens, run)["init_from"]
    new = model.state_dict()

    assert torch.equal(new["encoder.lstm.weight_ih_l0"], old["encoder.lstm.weight_ih_l0"])
    emb_new, emb_old = new["encoder.embedding.weight"], old["encoder.embedding.weight"]
    assert torch.equal(emb_new[3], emb_old[5]) and torch.equal(emb_new[5], emb_old[3])  # by token
    assert torch.equal(emb_new[4], before["encoder.embedding.weight"][4])  # "then" is new
    assert torch.equal(new["nav_head.weight"][:6], old["nav_head.weight"])
    assert torch.equal(new["nav_head.weight"][6], before["nav_head.weight"][6])  # <first_goal> is new
    lead = 2 * 10 + 8
    ask_new, ask_old = new["ask_head.0.weight"], old["ask_head.0.weight"]
    assert torch.equal(ask_new[:, : lead + 6], ask_old[:, : lead + 6])
    assert torch.equal(ask_new[:, lead + 7 :], ask_old[:, lead + 6 :])  # budget block after the new class
    assert torch.equal(ask_new[:, lead + 6], before["ask_head.0.weight"][:, lead + 6])
    assert torch.equal(new["nav_embedding.weight"][:8], old["nav_embedding.weight"])
    assert entry["iteration"] == 7 and entry["shared_tokens"] == 5 and "nav_head.weight" in entry["partly_copied"]


def test_com_input_columns_start_at_zero(tmp_path: Path) -> None:
    tokens = ["<PAD>", "<UNK>", "<EOS>", "sofa"]
    run, _, old = _source(tmp_path, tokens)
    config = load_config("verbal_hard", dict(SIZES, extra_input_size=5))
    model = build_model(config, len(tokens), 2, torch.device("cpu"))
    assert model.lstm.weight_ih[:, -5:].abs().sum() > 0  # initialised at random before the warm start
    warm_start(model, config, tokens, run)
    width = old["lstm.weight_ih"].shape[1]
    assert torch.equal(model.lstm.weight_ih[:, :width], old["lstm.weight_ih"])
    assert torch.equal(model.lstm.weight_ih[:, width:], torch.zeros(model.lstm.weight_ih.shape[0], 5))
    # so the extra input changes nothing yet: the gates see the source's input columns only
    x = torch.randn(3, width + 5)
    y = x.clone()
    y[:, width:] = 100.0 * torch.randn(3, 5)
    assert torch.allclose(x @ model.lstm.weight_ih.T, y @ model.lstm.weight_ih.T)


def test_run_without_checkpoint_is_refused(tmp_path: Path) -> None:
    config = load_config("verbal_hard", SIZES)
    model = build_model(config, 4, 2, torch.device("cpu"))
    with pytest.raises(DataError, match="init_from"):
        warm_start(model, config, ["<PAD>", "<UNK>", "<EOS>", "x"], tmp_path)
