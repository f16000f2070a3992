"""One batched episode rollout under training or test conditions (docs/reference/oracles.md §4, docs/reference/model_training.md §3-§4).

:class:`Rollout` is the module that :class:`~torch.nn.parallel.DistributedDataParallel` wraps:
one ``forward`` runs a whole batch of episodes and returns the episode loss, so one forward is
followed by exactly one backward.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import torch
from torch import nn

from vnla_tools.agent.ask_teacher import REASONS
from vnla_tools.agent.config import AgentConfig
from vnla_tools.agent.env import EpisodeBatch
from vnla_tools.agent.model import VNLAModel, ask_loss_scores
from vnla_tools.agent.vocab import Vocab
from vnla_tools.errors import DataError
from vnla_tools.nav.actions import ASK, ASK_IGNORE, ASK_START, DONT_ASK, END, FIRST_GOAL, FORWARD, IGNORE, START

NAV_POLICIES = ("model", "teacher", "random-walk")
ASK_POLICIES = ("learned", "teacher", "none", "first", "random")


@dataclass(frozen=True)
class RolloutMode:
    """How one rollout chooses actions and asks.

    ``train_conditions``: dropout on, advisor forcing, ``nav_feedback`` for the nav action and the
    asking teacher's decision for a learned ask head; otherwise argmax nav/ask, no forcing.
    """

    nav_policy: str = "model"
    ask_policy: str = "learned"
    train_conditions: bool = False
    nav_feedback: str = "sample"
    compute_loss: bool = False


@dataclass
class RolloutResult:
    loss: torch.Tensor | None  # Σ_t L_nav + Σ_t L_ask (None without loss)
    nav_loss: float
    ask_loss: float
    steps: int


def _masked_ce(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Cross-entropy averaged over items whose target is not -1 (0 when there is none)."""
    keep = target >= 0
    if not bool(keep.any()):
        return logits.sum() * 0.0
    return nn.functional.cross_entropy(logits[keep], target[keep])


class Rollout(nn.Module):
    """Drives a :class:`VNLAModel` (or a reference policy when ``model`` is None) through an :class:`EpisodeBatch`."""

    def __init__(self, model: VNLAModel | None, vocab: Vocab, config: AgentConfig) -> None:
        super().__init__()
        self.model = model
        self.vocab = vocab
        self.max_input_length = config.data.max_input_length
        self.ask_loss_on_probabilities = bool(config.model.ask_loss_on_probabilities)
        self.nav_classes = np.array(config.model.nav_classes, dtype=np.int64)
        to_class = np.full(FIRST_GOAL + 1, -1, dtype=np.int64)
        to_class[self.nav_classes] = np.arange(len(self.nav_classes))
        to_class[IGNORE] = -1
        self.to_class = to_class
        self.forward_class = int(np.flatnonzero(self.nav_classes == FORWARD)[0])
        self.walk_classes = np.array(
            [c for c in config.model.nav_classes if c not in (END, START, FIRST_GOAL)], dtype=np.int64
        )
        self.reencode_all = config.episode.reencode == "all"
        self.sample_source: Callable[[torch.Tensor], np.ndarray] | None = None  # replay hook: nav samples
        self.trace: Callable[[dict[str, Any]], None] | None = None  # replay hook: per-step record

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device if self.model is not None else torch.device("cpu")

    @property
    def _model(self) -> VNLAModel:
        """The model, for the code paths of the model policy (which requires one)."""
        if self.model is None:
            raise DataError("the model policy needs a model", field="policy")
        return self.model

    def _encode(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        ids, lengths = self.vocab.encode(texts, self.max_input_length)
        dev = self.device
        return self._model.encode(torch.from_numpy(ids).to(dev), torch.from_numpy(lengths))

    def _reencode(
        self, ctx: torch.Tensor, mask: torch.Tensor, batch: EpisodeBatch, rows: np.ndarray
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Re-encode only ``rows`` (their instruction changed); widen the context if needed."""
        new_ctx, new_mask = self._encode([batch.instructions[r] for r in rows.tolist()])
        width = max(ctx.shape[1], new_ctx.shape[1])
        if ctx.shape[1] < width:
            pad = width - ctx.shape[1]
            ctx = torch.cat([ctx, ctx.new_zeros(ctx.shape[0], pad, ctx.shape[2])], dim=1)
            mask = torch.cat([mask, mask.new_ones(mask.shape[0], pad)], dim=1)
        if new_ctx.shape[1] < width:
            pad = width - new_ctx.shape[1]
            new_ctx = torch.cat([new_ctx, new_ctx.new_zeros(new_ctx.shape[0], pad, new_ctx.shape[2])], dim=1)
            new_mask = torch.cat([new_mask, new_mask.new_ones(new_mask.shape[0], pad)], dim=1)
        index = (torch.from_numpy(rows).to(ctx.device),)
        return ctx.index_put(index, new_ctx.to(ctx.dtype)), mask.index_put(index, new_mask)  # autocast may differ

    def forward(
        self, batch: EpisodeBatch, mode: RolloutMode, generator: torch.Generator, rng: np.random.Generator
    ) -> RolloutResult:
        """Roll ``batch`` out to the end; returns the summed loss when ``mode.compute_loss``."""
        if mode.nav_policy not in NAV_POLICIES or mode.ask_policy not in ASK_POLICIES:
            raise DataError(f"unknown policy {mode.nav_policy}/{mode.ask_policy}", field="policy")
        use_model = mode.nav_policy == "model"
        if not use_model and mode.ask_policy == "learned":
            raise DataError("the learned ask policy needs a model", field="ask_policy")
        if mode.ask_policy == "random":
            batch.draw_random_asks()
        b = batch.size
        dev = self.device
        total: torch.Tensor | None = None
        nav_sum = ask_sum = 0.0
        if use_model:
            model = self._model
            ctx, mask = self._encode(batch.instructions)
            h = torch.zeros(b, model.hidden_size, device=dev)
            c = torch.zeros_like(h)
            cov = torch.zeros(b, ctx.shape[1], model.coverage_size, device=dev)
        prev_action: np.ndarray = np.full(b, START, dtype=np.int64)
        prev_ask = np.full(b, ASK_START, dtype=np.int64)
        steps = 0
        while not batch.done:
            nav_allowed = np.ones((b, len(self.nav_classes)), dtype=bool)
            nav_allowed[:, self.forward_class] = batch.sim.nav_count > 1
            targets = batch.nav_targets() if (mode.compute_loss or mode.nav_policy == "teacher") else None
            if use_model:
                feat = batch.feature_tensor(dev)
                a_in = torch.from_numpy(prev_action).to(dev)
                budget = torch.from_numpy(np.clip(batch.queries_unused, 0, None)).to(dev)
                allowed_t = torch.from_numpy(nav_allowed).to(dev)
                out1 = model.decode(
                    a_in, torch.from_numpy(prev_ask).to(dev), feat, h, c, ctx, mask, cov, allowed_t, budget=budget
                )
                nav_dist = out1.nav_softmax.detach().float().cpu().numpy()
            else:
                own = self._reference_actions(batch, mode.nav_policy, targets, nav_allowed, rng)
                nav_dist = np.eye(len(self.nav_classes))[np.maximum(self.to_class[own], 0)]
            ask_target, reason = batch.ask_targets(nav_dist, self.forward_class)
            ask = self.ask_decision(batch, mode, ask_target, out1.ask_logits if use_model else None)
            changed = batch.request_help(ask == ASK, [REASONS[r] for r in reason])
            if use_model:
                if len(changed):
                    if self.reencode_all:  # the original: the whole batch, fresh dropout masks for every row
                        ctx, mask = self._encode(batch.instructions)
                    else:
                        ctx, mask = self._reencode(ctx, mask, batch, changed)
                    cov = torch.zeros(b, ctx.shape[1], model.coverage_size, device=dev)
                out2 = model.decode(a_in, torch.from_numpy(ask).to(dev), feat, h, c, ctx, mask, cov, allowed_t)
                h, c, cov = out2.h, out2.c, cast(torch.Tensor, out2.cov)  # pass 2 has it
                if mode.compute_loss:
                    nav_t = torch.from_numpy(self.to_class[targets]).to(dev)
                    step_loss = _masked_ce(out2.nav_logits, nav_t)
                    nav_sum += float(step_loss.detach())
                    if mode.ask_policy == "learned":
                        ask_t = torch.from_numpy(np.where(ask_target == ASK_IGNORE, -1, ask_target)).to(dev)
                        ask_loss = _masked_ce(
                            ask_loss_scores(cast(torch.Tensor, out1.ask_logits), self.ask_loss_on_probabilities), ask_t
                        )
                        ask_sum += float(ask_loss.detach())
                        step_loss = step_loss + ask_loss
                    aux = getattr(model.extra_module, "auxiliary_loss", None)  # COM detection loss (com_module)
                    aux_loss = aux(batch, feat) if aux is not None else None
                    if aux_loss is not None:
                        step_loss = step_loss + aux_loss
                    total = step_loss if total is None else total + step_loss
                own = self._model_actions(out2.nav_logits, out2.nav_softmax, mode, targets, generator)
            action = batch.force(own) if mode.train_conditions else own
            if self.trace is not None and use_model:
                self.trace(
                    {
                        "t": steps,
                        "pass1": out1,
                        "pass2": out2,
                        "nav_target": targets,
                        "ask_target": ask_target,
                        "reason": reason,
                        "ask": ask,
                        "sampled": own,
                        "action": action,
                    }
                )
            batch.step(action)
            prev_action = action
            prev_ask = ask
            steps += 1
        return RolloutResult(total, nav_sum, ask_sum, steps)

    def ask_decision(
        self, batch: EpisodeBatch, mode: RolloutMode, target: np.ndarray, logits: torch.Tensor | None
    ) -> np.ndarray:
        """The ask actions of a step (``<ignore>`` for ended episodes, never ``ask`` without budget)."""
        policy = mode.ask_policy
        if policy == "learned":
            ask = target.copy() if mode.train_conditions else cast(torch.Tensor, logits).argmax(dim=1).cpu().numpy()
        elif policy == "teacher":
            ask = target.copy()
        elif policy == "none":
            ask = np.full(batch.size, DONT_ASK, dtype=np.int64)
        elif policy == "first":
            ask = np.where(batch.queries_unused > 0, ASK, DONT_ASK)
        else:
            t = min(batch.time_step, batch.random_ask_plan.shape[1] - 1)
            ask = np.where(batch.random_ask_plan[:, t] & (batch.queries_unused > 0), ASK, DONT_ASK)
        ask = np.asarray(ask, dtype=np.int64)
        ask[batch.queries_unused <= 0] = DONT_ASK
        ask[batch.ended] = ASK_IGNORE
        return ask

    def _model_actions(
        self,
        logits: torch.Tensor,
        soft: torch.Tensor,
        mode: RolloutMode,
        targets: np.ndarray | None,
        generator: torch.Generator,
    ) -> np.ndarray:
        if mode.train_conditions and mode.nav_feedback == "sample" and self.sample_source is not None:
            cls = self.sample_source(soft)
        elif mode.train_conditions and mode.nav_feedback == "sample":
            cls = torch.multinomial(soft.detach().float().cpu(), 1, generator=generator).squeeze(1).numpy()
        elif mode.train_conditions and mode.nav_feedback == "teacher":
            return np.where(targets == IGNORE, END, cast(np.ndarray, targets))
        else:
            cls = logits.argmax(dim=1).cpu().numpy()
        return self.nav_classes[cls]

    def _reference_actions(
        self,
        batch: EpisodeBatch,
        policy: str,
        targets: np.ndarray | None,
        allowed: np.ndarray,
        rng: np.random.Generator,
    ) -> np.ndarray:
        if policy == "teacher":
            return np.where((targets == IGNORE) & batch.ended, END, cast(np.ndarray, targets))
        moves = allowed[:, self.to_class[self.walk_classes]]
        pick = (rng.random((batch.size, 1)) * moves.sum(axis=1, keepdims=True)).astype(np.int64)
        col = (np.cumsum(moves, axis=1) <= pick).sum(axis=1)
        return self.walk_classes[col]
