"""VNLA's model (docs/reference/model_training.md §2-§3): instruction encoder, attention decoder with coverage, ask head.

All sizes come from the config. ``nav_classes`` lists the agent actions the navigation head
predicts (6 for VNLA; append ``<first_goal>`` for multi-priority agents). ``extra_input_size``
adds a per-step vector to the decoder LSTM input in both passes (the COM module's Output B):
pass ``extra_module`` (an ``nn.Module`` mapping the feature [B, D] to [B, N], with ``output_size``).

``mp_ask_head``: ``mlp`` (VNLA's ask head, the default) or ``lstm`` (the multi-priority code's: one
LSTM step over the same detached input, started from the decoder's previous state (h, c) — which is
not detached, so the ask loss reaches the decoder through it — then Linear(hidden→2)).
``ask_loss_on_probabilities`` (the same code's double softmax) is applied to the loss by
:func:`ask_loss_scores`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from vnla_tools.agent.config import AgentConfig
from vnla_tools.nav.actions import FIRST_GOAL, FORWARD

NEG_INF = float("-inf")


MaskSource = Callable[[str, tuple[int, ...]], torch.Tensor]


class SeededDropout(nn.Module):
    """Dropout drawing its masks from the model's own ``torch.Generator`` (no global RNG).

    A ``mask_source`` (replay hook, e.g. ``vnla check-train``) supplies the keep masks instead:
    it is called with the layer's name and the input's shape and returns a bool tensor.
    """

    def __init__(self, p: float) -> None:
        super().__init__()
        self.p = p
        self.generator: torch.Generator | None = None
        self.mask_source: MaskSource | None = None
        self.name = ""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0.0:
            return x
        if self.mask_source is not None:
            keep = self.mask_source(self.name, tuple(x.shape)).to(x.device)
        else:
            keep = torch.rand(x.shape, generator=self.generator, device=x.device) >= self.p
        return x * keep / (1.0 - self.p)


def init_parameters(module: nn.Module, generator: torch.Generator) -> None:
    """PyTorch's default initialisations, drawn from ``generator`` (same seed -> same weights)."""
    for sub in module.modules():
        if isinstance(sub, nn.Linear):
            nn.init.kaiming_uniform_(sub.weight, a=math.sqrt(5), generator=generator)
            if sub.bias is not None:
                bound = 1 / math.sqrt(sub.in_features)
                nn.init.uniform_(sub.bias, -bound, bound, generator=generator)
        elif isinstance(sub, (nn.LSTM, nn.LSTMCell, nn.GRUCell)):
            bound = 1 / math.sqrt(sub.hidden_size)
            for weight in sub.parameters():
                nn.init.uniform_(weight, -bound, bound, generator=generator)
        elif isinstance(sub, nn.Embedding):
            nn.init.normal_(sub.weight, generator=generator)
            if sub.padding_idx is not None:
                with torch.no_grad():
                    sub.weight[sub.padding_idx].fill_(0)


class Encoder(nn.Module):
    """Embedding (padding row 0) -> dropout -> LSTM over the packed sequence -> dropout."""

    def __init__(self, vocab_size: int, embed_size: int, hidden_size: int, dropout: float) -> None:
        super().__init__()
        self.embedding = nn.Embedding(vocab_size, embed_size, padding_idx=0)
        self.lstm = nn.LSTM(embed_size, hidden_size, batch_first=True)
        self.drop = SeededDropout(dropout)

    def forward(self, ids: torch.Tensor, lengths: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Context [B, L, H] and pad mask [B, L] (True at ``<PAD>``), L = longest instruction."""
        width = int(lengths.max())
        ids = ids[:, :width]
        emb = self.drop(self.embedding(ids))
        packed = pack_padded_sequence(emb, lengths.cpu(), batch_first=True, enforce_sorted=False)
        out, _ = self.lstm(packed)
        ctx, _ = pad_packed_sequence(out, batch_first=True, total_length=width)
        return self.drop(ctx), ids == 0


@dataclass
class DecoderOutput:
    nav_logits: torch.Tensor  # [B, K]
    nav_softmax: torch.Tensor  # [B, K]
    ask_logits: torch.Tensor | None  # [B, 2] (pass 1 only)
    h: torch.Tensor
    c: torch.Tensor
    cov: torch.Tensor | None  # new coverage (pass 2 only)


class VNLAModel(nn.Module):
    """Encoder + decoder step + ask head; see module docstring."""

    def __init__(self, config: AgentConfig, vocab_size: int, extra_module: nn.Module | None = None) -> None:
        super().__init__()
        self.extra_module = extra_module
        self.nav_classes = list(config.model.nav_classes)
        hidden, feat, cov = config.model.hidden_size, config.model.img_feature_size, config.model.coverage_size
        drop = config.model.dropout_ratio
        self.forward_class = self.nav_classes.index(FORWARD)
        self.encoder = Encoder(vocab_size, config.model.word_embed_size, hidden, drop)
        nav_rows = FIRST_GOAL + 1 if FIRST_GOAL in self.nav_classes else FIRST_GOAL
        self.nav_embedding = nn.Embedding(nav_rows, config.model.nav_embed_size, padding_idx=0)
        self.ask_embedding = nn.Embedding(4, config.model.ask_embed_size)
        self.extra_input_size = int(getattr(extra_module, "output_size", config.model.extra_input_size))
        in_size = config.model.nav_embed_size + config.model.ask_embed_size + feat + self.extra_input_size
        self.drop = SeededDropout(drop)
        self.lstm = nn.LSTMCell(in_size, hidden)
        self.cov_proj = nn.Linear(cov, hidden)
        self.attn_in = nn.Linear(hidden, hidden, bias=False)
        self.attn_out = nn.Linear(2 * hidden, hidden, bias=False)
        self.cov_gru = nn.GRUCell(2 * hidden + 1, cov)
        self.nav_head = nn.Linear(hidden, len(self.nav_classes))
        self.budget_embedding = nn.Embedding(config.episode.max_ask_budget, config.model.budget_embed_size)
        ask_in = 2 * hidden + feat + len(self.nav_classes) + config.model.budget_embed_size
        self.ask_lstm: nn.LSTMCell | None = None
        self.ask_head: nn.Module
        if config.model.mp_ask_head == "lstm":
            self.ask_lstm = nn.LSTMCell(ask_in, hidden)
            self.ask_head = nn.Linear(hidden, 2)
        else:
            self.ask_head = nn.Sequential(
                nn.Linear(ask_in, config.model.ask_hidden_size),
                nn.ReLU(),
                SeededDropout(drop),
                nn.Linear(config.model.ask_hidden_size, 2),
            )
        self.detach_ask_features = not config.model.backprop_ask_features
        self.detach_softmax = not config.model.backprop_softmax
        self.hidden_size, self.coverage_size = hidden, cov
        self.pass1_no_graph = True  # False: record pass 1's decoder graph as before (benchmarks/train_speed.py)

    def set_generator(self, generator: torch.Generator) -> None:
        """Make every dropout layer draw from ``generator``."""
        for sub in self.modules():
            if isinstance(sub, SeededDropout):
                sub.generator = generator

    def set_mask_source(self, source: MaskSource | None) -> None:
        """Replay hook: every dropout layer takes its keep masks from ``source`` (None: its generator)."""
        for name, sub in self.named_modules():
            if isinstance(sub, SeededDropout):
                sub.mask_source, sub.name = source, name

    def encode(self, ids: torch.Tensor, lengths: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.encoder(ids, lengths)

    def decode(
        self,
        prev_action: torch.Tensor,
        ask: torch.Tensor,
        feature: torch.Tensor,
        h: torch.Tensor,
        c: torch.Tensor,
        ctx: torch.Tensor,
        mask: torch.Tensor,
        cov: torch.Tensor,
        nav_mask: torch.Tensor,
        budget: torch.Tensor | None = None,
        extra: torch.Tensor | None = None,
    ) -> DecoderOutput:
        """One decoding pass. With ``budget`` it is pass 1 (ask head, no coverage update); else pass 2.

        ``nav_mask`` [B, K] is False for classes masked to −∞ (forward without a candidate).
        ``extra`` [B, extra_input_size] is appended to the LSTM input; when it is None and the model
        has an ``extra_module`` (e.g. the COM module, with an ``output_size`` attribute), that module
        computes it from ``feature`` in each pass.
        """
        # Pass 1 feeds only the ask head, whose input is detached: no gradient can reach the decoder
        # from it, so it builds no autograd graph there (same values, less work).
        graph = torch.is_grad_enabled() and not (
            budget is not None and self.detach_ask_features and self.pass1_no_graph
        )
        with torch.set_grad_enabled(graph):
            parts = [self.nav_embedding(prev_action), self.ask_embedding(ask), feature]
            if self.extra_input_size:
                parts.append(cast(nn.Module, self.extra_module)(feature) if extra is None else extra)
            x = self.drop(torch.cat(parts, dim=1))
            h1, c1 = self.lstm(x, (h, c))
            o = self.drop(h1)
            ctx_cov = ctx + self.cov_proj(cov)
            score = torch.bmm(ctx_cov, self.attn_in(o).unsqueeze(2)).squeeze(2)
            alpha = F.softmax(score.masked_fill(mask, NEG_INF), dim=1)
            attended = torch.bmm(alpha.unsqueeze(1), ctx_cov).squeeze(1)
            h_tilde = torch.tanh(self.attn_out(torch.cat([attended, o], dim=1)))
            logits = self.nav_head(h_tilde).masked_fill(~nav_mask, NEG_INF)
            soft = F.softmax(logits, dim=1)
        ask_logits = None
        new_cov = None
        if budget is not None:
            soft_in = soft.detach() if self.detach_softmax else soft
            ask_in = torch.cat([h_tilde, o, feature, soft_in, self.budget_embedding(budget)], dim=1)
            if self.detach_ask_features:
                ask_in = ask_in.detach()
            if self.ask_lstm is not None:
                ask_h, _ = self.ask_lstm(ask_in, (h, c))  # its own new state is discarded
                ask_logits = self.ask_head(ask_h)
            else:
                ask_logits = self.ask_head(ask_in)
            no_budget = torch.stack([torch.zeros_like(budget, dtype=torch.bool), budget <= 0], dim=1)
            ask_logits = ask_logits.masked_fill(no_budget, NEG_INF)
        else:
            b, length, _ = ctx_cov.shape
            gru_in = torch.cat([ctx_cov, o.unsqueeze(1).expand(b, length, o.shape[1]), alpha.unsqueeze(2)], dim=2)
            new_cov = self.cov_gru(gru_in.reshape(b * length, -1), cov.reshape(b * length, -1)).reshape(b, length, -1)
        return DecoderOutput(logits, soft, ask_logits, h1, c1, new_cov)


def ask_loss_scores(ask_logits: torch.Tensor, on_probabilities: bool) -> torch.Tensor:
    """What the ask loss's cross-entropy receives: the logits, or (``ask_loss_on_probabilities``, the
    multi-priority code) their softmax, which cross-entropy then treats as logits (softmax twice)."""
    return F.softmax(ask_logits, dim=1) if on_probabilities else ask_logits
