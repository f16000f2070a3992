"""The VNLA model: shapes, masks, detached ask head, seeded init, extra-input hook; vocab encoding."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from vnla_tools.agent.checkpoint import build_model
from vnla_tools.agent.config import AgentConfig, load_config
from vnla_tools.agent.vocab import Vocab, build_vocab
from vnla_tools.errors import DataError

B, D = 3, 8


def tiny_config(**extra):
    values = dict(
        img_feature_size=D,
        word_embed_size=8,
        hidden_size=12,
        ask_hidden_size=10,
        nav_embed_size=4,
        ask_embed_size=4,
        budget_embed_size=3,
        coverage_size=5,
    )
    values.update(extra)
    return load_config("verbal_hard", values)


def run_passes(model, budget=(2, 0, 1)):
    ids = torch.tensor([[5, 4, 2, 0], [6, 2, 0, 0], [4, 5, 6, 2]])
    lengths = torch.tensor([3, 2, 4])
    ctx, mask = model.encode(ids, lengths)
    h = torch.zeros(B, model.hidden_size)
    cov = torch.zeros(B, ctx.shape[1], model.coverage_size)
    allowed = torch.ones(B, 6, dtype=torch.bool)
    allowed[1, 4] = False
    feat = torch.randn(B, D, generator=torch.Generator().manual_seed(0))
    a = torch.full((B,), 6)
    q = torch.full((B,), 2)
    out1 = model.decode(a, q, feat, h, h, ctx, mask, cov, allowed, budget=torch.tensor(budget))
    out2 = model.decode(a, q, feat, h, h, ctx, mask, cov, allowed)
    return ctx, mask, out1, out2


def test_shapes_and_masks():
    model = build_model(tiny_config(), 7, 1, torch.device("cpu")).eval()
    ctx, mask, out1, out2 = run_passes(model)
    assert ctx.shape == (B, 4, 12) and mask.tolist()[1] == [False, False, True, True]
    assert out1.nav_logits.shape == (B, 6) and out1.ask_logits.shape == (B, 2) and out1.cov is None
    assert out2.ask_logits is None and out2.cov.shape == (B, 4, 5)
    assert out1.nav_logits[1, 4] == float("-inf") and out1.nav_softmax[1, 4] == 0
    assert out1.ask_logits[1, 1] == float("-inf") and torch.isfinite(out1.ask_logits[0]).all()
    assert torch.allclose(out1.nav_softmax.sum(1), torch.ones(B))
    assert model.nav_embedding.weight.shape[0] == 8 and model.budget_embedding.weight.shape[0] == 20
    assert model.nav_embedding.weight[0].abs().sum() == 0  # left (index 0) is the padding row, kept


def test_ask_loss_does_not_reach_the_decoder():
    model = build_model(tiny_config(), 7, 1, torch.device("cpu")).eval()
    _, _, out1, _ = run_passes(model)
    out1.ask_logits[0].sum().backward()
    assert model.ask_head[0].weight.grad is not None
    assert model.lstm.weight_ih.grad is None and model.encoder.lstm.weight_ih_l0.grad is None


def test_seeded_init_and_dropout_reproducible():
    a = build_model(tiny_config(), 7, 3, torch.device("cpu"))
    b = build_model(tiny_config(), 7, 3, torch.device("cpu"))
    c = build_model(tiny_config(), 7, 4, torch.device("cpu"))
    for (_, pa), (_, pb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(pa, pb)
    assert not torch.equal(a.lstm.weight_ih, c.lstm.weight_ih)
    outs = []
    for model in (a, b):
        model.train()
        model.set_generator(torch.Generator().manual_seed(9))
        outs.append(run_passes(model)[3].nav_logits)
    assert torch.equal(outs[0], outs[1])


def test_extra_input_module_and_first_goal_class():
    class Extra(torch.nn.Module):
        output_size = 5

        def __init__(self):
            super().__init__()
            self.proj = torch.nn.Linear(D, 5)

        def forward(self, feature):
            return self.proj(feature)

    config = tiny_config(nav_classes=[0, 1, 2, 3, 4, 5, 8])
    from vnla_tools.agent.model import VNLAModel

    model = VNLAModel(config, 7, extra_module=Extra()).eval()
    assert model.lstm.input_size == 4 + 4 + D + 5
    assert model.nav_embedding.weight.shape[0] == 9 and model.nav_head.out_features == 7
    allowed = torch.ones(B, 7, dtype=torch.bool)
    ids = torch.tensor([[4, 2], [5, 2], [6, 2]])
    ctx, mask = model.encode(ids, torch.tensor([2, 2, 2]))
    h = torch.zeros(B, 12)
    out = model.decode(
        torch.full((B,), 8),
        torch.zeros(B, dtype=torch.long),
        torch.randn(B, D),
        h,
        h,
        ctx,
        mask,
        torch.zeros(B, 2, 5),
        allowed,
    )
    out.nav_logits.sum().backward()
    assert model.extra_module.proj.weight.grad is not None


def test_vocab_encoding_reverses_and_pads():
    vocab = build_vocab(["find a chair .", "find a bed ."])
    assert vocab.tokens[:3] == ["<PAD>", "<UNK>", "<EOS>"]
    assert vocab.tokens[3:6] == ["find", "a", "."]  # most frequent first, ties by first appearance
    ids, lengths = vocab.encode(["find a lamp ."], 8)
    expected = [vocab.index["."], 1, vocab.index["a"], vocab.index["find"], 2, 0, 0, 0]
    assert ids[0].tolist() == expected and lengths.tolist() == [5]
    assert len(vocab.encode(["w " * 48], 50)[0][0]) == 50
    with pytest.raises(DataError):
        vocab.encode(["w " * 49], 50)
    merged = vocab.merged(["go", "find", "forward"])
    assert merged.tokens[-2:] == ["go", "forward"] and len(merged) == len(vocab) + 2
    with pytest.raises(DataError):
        Vocab(["a", "b", "c"])


def test_config_chain_overrides_and_errors(tmp_path):
    cpu = load_config("cpu_default")
    assert cpu.name == "cpu_default" and cpu.episode.advisor == "verbal_hard" and cpu.model.hidden_size == 256
    hard = load_config("verbal_hard", {"n_iters": 7, "seed": None})
    assert hard.training.n_iters == 7 and hard.training.seed == 1 and hard.episode.max_ask_budget == 20
    assert load_config("verbal_easy").episode.advisor == "verbal_easy"
    assert load_config("noroom").data.task_kind == "noroom" and load_config("noroom").training.log_every == 800
    bad = tmp_path / "bad.json"
    bad.write_text('{"base": "verbal_hard", "hiden_size": 3}')
    with pytest.raises(DataError, match="hiden_size"):
        load_config(bad)
    bad.write_text('{"advisor": "verbal_medium"}')
    with pytest.raises(DataError, match="advisor"):
        load_config(bad)
    bad.write_text('{"nav_classes": [0, 1, 2, 3, 4, 5, 6, 8]}')
    with pytest.raises(DataError, match="nav_classes"):
        load_config(bad)
    with pytest.raises(DataError, match="unknown config"):
        load_config("no_such_config")
    with pytest.raises(DataError, match="hiden_size"):
        load_config("cpu_default", {"hiden_size": 3})


def test_config_is_typed_frozen_and_round_trips_to_the_flat_file_form():
    com = load_config("cpu_com")
    flat = com.to_dict()
    assert list(flat)[-1] == "name" and list(flat)[:2] == ["task_kind", "no_room"]
    assert flat["nav_classes"] == [0, 1, 2, 3, 4, 5] and isinstance(com.model.nav_classes, tuple)
    assert flat["com"] == {"variant": "com", "norm": "pmi", "hidden_sizes": [256, 128], "output": "mean"}
    assert com.com.settings is not None and com.com.settings.hidden_sizes == (256, 128)
    assert AgentConfig.from_dict(flat) == com
    with pytest.raises(dataclasses.FrozenInstanceError):
        com.training.seed = 2  # type: ignore[misc]
    assert com.replace(n_iters=3).training.n_iters == 3 and com.training.n_iters == 1500


def test_lstm_ask_head_starts_from_the_decoder_state():
    model = build_model(tiny_config(mp_ask_head="lstm"), 7, 1, torch.device("cpu")).eval()
    ask_in = 2 * 12 + D + 6 + 3
    assert model.ask_lstm.input_size == ask_in and model.ask_lstm.hidden_size == 12 and model.ask_head.in_features == 12
    ids = torch.tensor([[5, 4, 2], [6, 2, 0], [4, 5, 2]])
    ctx, mask = model.encode(ids, torch.tensor([3, 2, 3]))
    feat = torch.randn(B, D, generator=torch.Generator().manual_seed(0))
    cov = torch.zeros(B, 3, 5)
    allowed = torch.ones(B, 6, dtype=torch.bool)
    h = torch.randn(B, 12, generator=torch.Generator().manual_seed(1), requires_grad=True)
    c = torch.randn(B, 12, generator=torch.Generator().manual_seed(2))
    a, q, budget = torch.full((B,), 6), torch.full((B,), 2), torch.tensor([2, 0, 1])
    out = model.decode(a, q, feat, h, c, ctx, mask, cov, allowed, budget=budget)
    assert out.ask_logits[1, 1] == float("-inf") and torch.isfinite(out.ask_logits[0]).all()
    # the head's LSTM step is initialised with (h, c): the same input from a zero state differs
    zero = model.decode(a, q, feat, torch.zeros(B, 12), torch.zeros(B, 12), ctx, mask, cov, allowed, budget=budget)
    assert not torch.allclose(out.ask_logits[0], zero.ask_logits[0])
    # only the input is detached: the ask loss reaches the decoder state through h
    out.ask_logits[0].sum().backward()
    assert h.grad is not None and h.grad.abs().sum() > 0
    assert model.ask_lstm.weight_ih.grad is not None


def test_ask_loss_on_probabilities_is_cross_entropy_over_softmax_outputs():
    import math

    from vnla_tools.agent.model import ask_loss_scores
    from vnla_tools.agent.rollout import _masked_ce

    logits = torch.tensor([[2.0, -1.0], [0.5, float("-inf")], [-0.3, 0.7], [1.0, 1.0]])
    target = torch.tensor([1, 0, 0, -1])  # the last item's target is <ignore>
    expected = []
    for row, t in zip(logits.tolist(), target.tolist()):
        if t < 0:
            continue
        exps = [math.exp(v) for v in row]
        probs = [e / sum(exps) for e in exps]  # the head's softmax ...
        expected.append(-math.log(math.exp(probs[t]) / sum(math.exp(p) for p in probs)))  # ... fed to CE as logits
    got = _masked_ce(ask_loss_scores(logits, True), target)
    assert float(got) == pytest.approx(sum(expected) / len(expected), rel=1e-6)
    plain = _masked_ce(ask_loss_scores(logits, False), target)
    assert float(plain) == pytest.approx(float(torch.nn.functional.cross_entropy(logits[:3], target[:3])))
    assert float(got) != pytest.approx(float(plain))
