"""Replay a captured training iteration of the original VNLA code (``vnla check-train``).

The capture (``train_capture.json.gz``, see its README) records one iteration step by step for
every batch row. Three stages, each through the toolkit's own environment, oracles and model:

1. **oracles**: the captured executed actions are fed in; every step's viewpoint, masks, help
   budget, ask target and reason, help request, subgoal, re-encoded instruction, navigation
   target, forced action and simulator action must equal the original's.
2. **loss**: the captured logits are fed in; every per-row and per-step navigation and ask loss
   term and the totals must equal the original's (relative 1e-5).
3. **model**: the captured dropout keep masks and navigation samples are injected through the
   replay hooks (``VNLAModel.set_mask_source``, ``Rollout.sample_source``); every step's logits,
   the loss and every parameter's gradient must equal the original's (relative 1e-4).

Help budgets are inputs (the original draws them from Python's global ``random``); the toolkit's
help-budget rule is checked separately with those draws (``random.seed(hparams.seed)``, one
``random()`` per row, README quirk 2).
"""

from __future__ import annotations

import base64
import gzip
import json
import math
import random
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from vnla_tools.agent.ask_teacher import REASONS
from vnla_tools.agent.checkpoint import load_checkpoint
from vnla_tools.agent.data import AgentData
from vnla_tools.agent.env import EnvSettings, EpisodeBatch
from vnla_tools.agent.evaluator import run_config
from vnla_tools.agent.model import VNLAModel
from vnla_tools.agent.original_checkpoint import WEIGHT_TABLE
from vnla_tools.agent.rollout import Rollout, RolloutMode
from vnla_tools.agent.tasks import help_budgets
from vnla_tools.agent.vocab import read_vocab
from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.nav.actions import ASK, ASK_IGNORE, FORWARD, agent_to_sim

LOSS_RTOL = 1e-5
MODEL_RTOL = 1e-4
DROPOUT_NAMES = {"encoder.drop": "encoder.drop", "decoder.drop": "drop", "decoder.ask_predictor.2": "ask_head.2"}


@dataclass
class Difference:
    stage: str
    step: int | None
    row: int | None
    field: str
    ours: Any
    theirs: Any

    def line(self) -> str:
        where = ", ".join(
            p
            for p in (
                f"step {self.step}" if self.step is not None else "",
                f"row {self.row}" if self.row is not None else "",
            )
            if p
        )
        return f"{self.stage}: {where + ': ' if where else ''}{self.field}: toolkit {self.ours!r}, original {self.theirs!r}"


@dataclass
class TrainCheckReport:
    steps: int = 0
    rows: int = 0
    compared: dict[str, int] = field(default_factory=lambda: {"oracles": 0, "loss": 0, "model": 0})
    worst: dict[str, float] = field(default_factory=lambda: {"loss": 0.0, "model": 0.0})
    differences: list[Difference] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.differences

    def equal(self, stage: str, step: int | None, row: int | None, name: str, ours: Any, theirs: Any) -> None:
        self.compared[stage] += 1
        if ours != theirs:
            self.differences.append(Difference(stage, step, row, name, ours, theirs))

    def close(
        self, stage: str, step: int | None, row: int | None, name: str, ours: Any, theirs: Any, rtol: float
    ) -> None:
        """Arrays equal within ``rtol`` relative (to max(|original|, 1)), -inf at the same places."""
        a = np.atleast_1d(np.asarray(ours, dtype=np.float64))
        b = np.atleast_1d(np.asarray(theirs, dtype=np.float64))
        self.compared[stage] += a.size
        if a.shape != b.shape or (np.isinf(a) != np.isinf(b)).any() or (np.isinf(a) & (a != b)).any():
            self.differences.append(Difference(stage, step, row, name, a.tolist(), b.tolist()))
            return
        finite = ~np.isinf(b)
        rel = float((np.abs(a[finite] - b[finite]) / np.maximum(np.abs(b[finite]), 1.0)).max()) if finite.any() else 0.0
        self.worst[stage] = max(self.worst[stage], rel)
        if not rel <= rtol:
            self.differences.append(Difference(stage, step, row, name, a.tolist(), b.tolist()))

    def lines(self, limit: int = 20) -> list[str]:
        out = [d.line() for d in self.differences[:limit]]
        if len(self.differences) > limit:
            out.append(f"... {len(self.differences) - limit} more differences")
        total = sum(self.compared.values())
        worst = max(self.worst.values())
        out.append(
            f"check-train: {self.steps} steps, {self.rows} rows, {total} terms compared "
            f"(oracles {self.compared['oracles']}, loss {self.compared['loss']}, model {self.compared['model']}), "
            f"worst relative difference {worst:.3g} (loss {self.worst['loss']:.3g}, model {self.worst['model']:.3g}): "
            + ("OK" if self.ok else f"{len(self.differences)} differences, first: {self.differences[0].line()}")
        )
        return out


def read_capture(path: Path) -> dict[str, Any]:
    """The capture JSON (``.json`` or ``.json.gz``) with the fields the replay needs."""
    try:
        opener = gzip.open if Path(path).suffix == ".gz" else open
        with opener(path, "rt") as handle:
            capture = json.load(handle)
    except FileNotFoundError:
        raise DataError("capture file not found", path=path) from None
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(f"not a JSON capture ({exc})", path=path) from None
    for key in ("hparams", "batch", "encodings", "steps", "loss", "grad_norms", "dropout_calls"):
        if key not in capture:
            raise DataError(f"capture lacks '{key}'", path=path, field=key)
    return capture


def _floats(values: list[Any]) -> list[float]:
    return [float(v) for v in values]


class _PythonUniform:
    """``rng.random(n)`` from Python's ``random`` module (the original's help-budget draws)."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)

    def random(self, n: int) -> np.ndarray:
        return np.array([self.rng.random() for _ in range(n)])


class _Setup:
    """Config, vocabulary, data and the captured batch's tasks and budgets."""

    def __init__(self, capture: dict[str, Any], run_dir: Path, root: DataRoot) -> None:
        self.capture = capture
        self.config = run_config(run_dir)
        self.run_dir = Path(run_dir)
        self.vocab = read_vocab(self.run_dir / "vocab.txt")
        self.data = AgentData(root, self.config)
        self.data.load_scans(["train"])
        by_id = {t.instr_id: t for t in self.data.tasks("train")}
        missing = [b["instr_id"] for b in capture["batch"] if b["instr_id"] not in by_id]
        if missing:
            raise DataError(f"capture episode {missing[0]} is not a task of the train split", field="batch")
        self.tasks = [by_id[b["instr_id"]] for b in capture["batch"]]
        self.traj_len = np.array([b["traj_len"] for b in capture["batch"]], dtype=np.int64)
        self.max_queries = np.array([b["max_queries"] for b in capture["batch"]], dtype=np.int64)
        self.settings = EnvSettings.from_config(self.config)

    def batch(self) -> EpisodeBatch:
        batch = EpisodeBatch(
            self.data.simulator(),
            self.data.features,
            self.tasks,
            self.traj_len,
            self.settings,
            np.random.default_rng(0),
        )
        batch.ask_budget = self.max_queries.copy()
        batch.queries_unused = self.max_queries.copy()
        return batch


def _check_budgets(setup: _Setup, report: TrainCheckReport) -> None:
    ours = setup.data.time_budgets(setup.tasks, "train")
    for r, (a, b) in enumerate(zip(ours, setup.traj_len.tolist())):
        report.equal("oracles", None, r, "traj_len", int(a), b)
    s = setup.settings
    draws = help_budgets(
        setup.traj_len,
        s.query_ratio,
        s.n_subgoal_steps,
        _PythonUniform(int(setup.capture["hparams"].get("seed", 1))),
        s.max_ask_budget,
    )
    for r, (a, b) in enumerate(zip(draws.tolist(), setup.max_queries.tolist())):
        report.equal("oracles", None, r, "max_queries", int(a), b)


def _check_encoding(
    setup: _Setup, encoding: dict[str, Any], texts: list[str], step: int | None, report: TrainCheckReport
) -> None:
    ids, lengths = setup.vocab.encode(texts, setup.config.data.max_input_length)
    for r, text in enumerate(texts):
        report.equal("oracles", step, r, "instruction", text, encoding["instructions"][r])
        n = int(lengths[r])
        report.equal(
            "oracles",
            step,
            r,
            "encoding",
            ids[r, :n].tolist(),
            [int(x) for x in encoding["seq"][r][: int(encoding["seq_lengths"][r])]],
        )


def replay_oracles(setup: _Setup, report: TrainCheckReport) -> list[dict[str, np.ndarray]]:
    """Stage 1; returns per step the toolkit's nav and ask targets (for stage 2)."""
    capture = setup.capture
    batch = setup.batch()
    rollout = Rollout(None, setup.vocab, setup.config)
    mode = RolloutMode("model", "learned", train_conditions=True, nav_feedback="sample", compute_loss=True)
    encodings = {e["created_in_step"]: e for e in capture["encodings"]}
    _check_encoding(setup, encodings[None], batch.instructions, None, report)
    targets = []
    for step in capture["steps"]:
        t = int(step["t"])
        rows = step["rows"]
        names = batch.sim.viewpoint_ids()
        for r, row in enumerate(rows):
            report.equal("oracles", t, r, "active", bool(~batch.ended[r]), bool(row["active"]))
            report.equal("oracles", t, r, "viewpoint", names[r], row["viewpoint"])
            report.equal("oracles", t, r, "viewIndex", int(batch.sim.view_index[r]), int(row["viewIndex"]))
            report.equal(
                "oracles", t, r, "nav_mask.forward", int(batch.sim.nav_count[r] <= 1), int(row["nav_mask"][FORWARD])
            )
            report.equal("oracles", t, r, "pass1_budget", int(batch.queries_unused[r]), int(row["pass1_budget"]))
        nav_dist = np.array([_floats(row["pass1_nav_softmax"]) for row in rows])
        ask_target, reason = batch.ask_targets(nav_dist, rollout.forward_class)
        ask = rollout.ask_decision(batch, mode, ask_target, None)
        nav_target = batch.nav_targets()
        for r, row in enumerate(rows):
            report.equal("oracles", t, r, "teacher_ask", int(ask_target[r]), int(row["teacher_ask"]))
            report.equal("oracles", t, r, "teacher_ask_reason", REASONS[reason[r]], row["teacher_ask_reason"])
            report.equal("oracles", t, r, "asked", bool(ask[r] == ASK and not batch.ended[r]), bool(row["asked"]))
        changed = batch.request_help(ask == ASK, [REASONS[x] for x in reason])
        for r, row in enumerate(rows):
            if r in changed:
                given = row["subgoal"] or {}
                report.equal("oracles", t, r, "subgoal", batch.subgoals[r][-1], given.get("verbal_subgoal"))
                report.equal(
                    "oracles",
                    t,
                    r,
                    "subgoal_actions",
                    batch.advice[r, : batch.advice_len[r]].tolist(),
                    given.get("subgoal_actions"),
                )
            report.equal("oracles", t, r, "pass2_budget", int(batch.queries_unused[r]), int(row["pass2_budget"]))
            report.equal("oracles", t, r, "pass2_ask_in", int(ask[r]), int(row["pass2_ask_in"]))
            report.equal("oracles", t, r, "teacher_nav", int(nav_target[r]), int(row["teacher_nav"]))
        if len(changed) or t in encodings:
            report.equal("oracles", t, None, "re-encoded", bool(len(changed)), t in encodings)
            if t in encodings:
                _check_encoding(setup, encodings[t], batch.instructions, t, report)
        pending = batch.advice_pos < batch.advice_len
        sampled = np.array([int(row["sampled_nav"]) for row in rows], dtype=np.int64)
        executed = batch.force(sampled)
        triples = agent_to_sim(batch.sim, executed, batch.current_goals())
        for r, row in enumerate(rows):
            report.equal("oracles", t, r, "forced_by_advisor", bool(pending[r]), bool(row["forced_by_advisor"]))
            report.equal("oracles", t, r, "executed_nav", int(executed[r]), int(row["executed_nav"]))
            report.equal(
                "oracles", t, r, "env_action", [int(x) for x in triples[r]], [int(x) for x in row["env_action"]]
            )
        targets.append({"nav": nav_target.copy(), "ask": np.where(ask_target == ASK_IGNORE, -1, ask_target)})
        batch.step(np.array([int(row["executed_nav"]) for row in rows], dtype=np.int64))
    for r, episode in enumerate(capture["batch"]):
        ids = setup.data.graphs[episode["scan"]].ids
        report.equal(
            "oracles",
            None,
            r,
            "agent_path",
            [ids[v] for v in batch.trajectory[r]],
            [p[0] for p in episode["agent_path"]],
        )
    return targets


def _ce(logits: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean over targets >= 0, per-row terms with 0 where ignored), the original criterion's way."""
    keep = target >= 0
    rows = torch.zeros(len(target), dtype=logits.dtype)
    if bool(keep.any()):
        rows[keep] = F.cross_entropy(logits[keep], target[keep], reduction="none")
        return F.cross_entropy(logits[keep], target[keep]), rows
    return logits.sum() * 0.0, rows


def replay_loss(setup: _Setup, targets: list[dict[str, np.ndarray]], report: TrainCheckReport) -> None:
    """Stage 2: loss terms from the captured logits and the toolkit's targets."""
    nav_total = ask_total = total = torch.zeros((), dtype=torch.float32)
    for step, tgt in zip(setup.capture["steps"], targets):
        t = int(step["t"])
        rows = step["rows"]
        nav_logits = torch.tensor([_floats(r["nav_logit"]) for r in rows], dtype=torch.float32)
        ask_logits = torch.tensor([_floats(r["ask_logit"]) for r in rows], dtype=torch.float32)
        nav_t = torch.from_numpy(np.where(tgt["nav"] == 7, -1, tgt["nav"]))
        nav_mean, nav_rows = _ce(nav_logits, nav_t)
        ask_mean, ask_rows = _ce(ask_logits, torch.from_numpy(tgt["ask"]))
        for r, row in enumerate(rows):
            report.close("loss", t, r, "nav_loss_row", float(nav_rows[r]), float(row["nav_loss_row"]), LOSS_RTOL)
            report.close("loss", t, r, "ask_loss_row", float(ask_rows[r]), float(row["ask_loss_row"]), LOSS_RTOL)
        report.close("loss", t, None, "nav_loss_step", float(nav_mean), float(step["nav_loss_step"]), LOSS_RTOL)
        report.close("loss", t, None, "ask_loss_step", float(ask_mean), float(step["ask_loss_step"]), LOSS_RTOL)
        nav_total = nav_total + nav_mean
        ask_total = ask_total + ask_mean
        total = total + (nav_mean + ask_mean)
    loss = setup.capture["loss"]
    report.close("loss", None, None, "loss.nav", float(nav_total), float(loss["nav"]), LOSS_RTOL)
    report.close("loss", None, None, "loss.ask", float(ask_total), float(loss["ask"]), LOSS_RTOL)
    report.close("loss", None, None, "loss.total", float(total), float(loss["total"]), LOSS_RTOL)


def _masks(capture: dict[str, Any]) -> Iterator[tuple[str, tuple[int, ...], torch.Tensor, int]]:
    """(toolkit layer name, shape, keep mask in batch-row order, call index) of every captured dropout call."""
    orders = [e["encoder_sorted_row_order"] for e in capture["encodings"]]
    for call in capture["dropout_calls"]:
        shape = tuple(int(x) for x in call["shape"])
        bits = np.unpackbits(np.frombuffer(base64.b64decode(call["keep_bits_b64"]), np.uint8))[: int(np.prod(shape))]
        keep = bits.reshape(shape).astype(bool)
        if call["module"] == "encoder.drop":  # stored in the encoder's length-sorted row order
            unsorted = np.empty_like(keep)
            unsorted[np.asarray(orders[call["encoding_index"]])] = keep
            keep = unsorted
        yield DROPOUT_NAMES.get(call["module"], call["module"]), shape, torch.from_numpy(keep), int(call["index"])


class _OutOfStep(Exception):
    """The toolkit's dropout calls left the captured sequence (the rollout took another path)."""


class _MaskReplay:
    """The captured keep masks, handed out in call order; a layer or shape out of step stops the replay."""

    def __init__(self, capture: dict[str, Any]) -> None:
        self.masks = list(_masks(capture))
        self.next = 0

    def __call__(self, name: str, shape: tuple[int, ...]) -> torch.Tensor:
        if self.next >= len(self.masks):
            raise _OutOfStep(f"dropout call {self.next}: toolkit {name} {shape}, beyond the {len(self.masks)} captured")
        want_name, want_shape, keep, index = self.masks[self.next]
        if (name, shape) != (want_name, want_shape):
            raise _OutOfStep(f"dropout call {index}: toolkit {name} {shape}, original {want_name} {want_shape}")
        self.next += 1
        return keep


def replay_model(setup: _Setup, report: TrainCheckReport) -> None:
    """Stage 3: the toolkit's rollout in training mode with the captured masks and samples; loss and gradients."""
    capture = setup.capture
    state = load_checkpoint(setup.run_dir / "checkpoints" / "last.pt")
    model = VNLAModel(setup.config, len(setup.vocab))
    model.load_state_dict(state["model"])
    model.train()
    masks = _MaskReplay(capture)
    model.set_mask_source(masks)
    rollout = Rollout(model, setup.vocab, setup.config)
    samples = iter(
        [np.array([int(r["sampled_nav"]) for r in step["rows"]], dtype=np.int64) for step in capture["steps"]]
    )
    rollout.sample_source = lambda soft: rollout.to_class[next(samples)]
    records: list[dict[str, Any]] = []
    rollout.trace = records.append
    mode = RolloutMode("model", "learned", train_conditions=True, nav_feedback="sample", compute_loss=True)
    try:
        result = rollout(setup.batch(), mode, torch.Generator(), np.random.default_rng(0))
    except _OutOfStep as exc:
        report.equal("model", len(records), None, "dropout call sequence", str(exc), "in step")
        return
    report.equal("model", None, None, "dropout calls", masks.next, len(masks.masks))
    report.equal("model", None, None, "steps", len(records), len(capture["steps"]))
    for step, rec in zip(capture["steps"], records):
        t = int(step["t"])
        for r, row in enumerate(step["rows"]):
            report.close(
                "model",
                t,
                r,
                "pass1_nav_logit",
                rec["pass1"].nav_logits[r].detach().tolist(),
                _floats(row["pass1_nav_logit"]),
                MODEL_RTOL,
            )
            report.close(
                "model",
                t,
                r,
                "ask_logit",
                rec["pass1"].ask_logits[r].detach().tolist(),
                _floats(row["ask_logit"]),
                MODEL_RTOL,
            )
            report.close(
                "model",
                t,
                r,
                "nav_logit",
                rec["pass2"].nav_logits[r].detach().tolist(),
                _floats(row["nav_logit"]),
                MODEL_RTOL,
            )
    report.close(
        "model", None, None, "loss.total", float(result.loss.detach()), float(capture["loss"]["total"]), MODEL_RTOL
    )
    result.loss.backward()
    params = dict(model.named_parameters())
    for original, toolkit in WEIGHT_TABLE:
        stats = capture["grad_norms"].get(original)
        grad = params[toolkit].grad
        if stats is None:
            report.equal(
                "model",
                None,
                None,
                f"grad {toolkit}",
                None if grad is None or not bool(grad.any()) else "nonzero",
                None,
            )
            continue
        if grad is None:
            report.equal("model", None, None, f"grad {toolkit}", None, "present")
            continue
        report.close(
            "model", None, None, f"grad norm {toolkit}", float(grad.norm()), float(stats["l2_float32"]), MODEL_RTOL
        )
        if stats.get("values_flat") is not None:
            scale = max(float(stats["abs_max"]), 1e-12)
            diff = (
                float(
                    np.abs(
                        grad.detach().reshape(-1).numpy().astype(np.float64)
                        - np.asarray(stats["values_flat"], dtype=np.float64)
                    ).max()
                )
                / scale
            )
            report.close("model", None, None, f"grad values {toolkit} (max |diff| / max |grad|)", diff, 0.0, MODEL_RTOL)


def check_train(capture_path: Path, run_dir: Path, root: DataRoot) -> TrainCheckReport:
    """Replay a captured original training iteration through the toolkit (see module docstring)."""
    if run_config(Path(run_dir)).episode.reencode != "all":
        raise DataError(
            "the run re-encodes only the changed rows; the original re-encodes all (config reencode: all)",
            path=run_dir,
            field="reencode",
        )
    capture = read_capture(Path(capture_path))
    setup = _Setup(capture, Path(run_dir), root)
    report = TrainCheckReport(steps=len(capture["steps"]), rows=len(capture["batch"]))
    _check_budgets(setup, report)
    targets = replay_oracles(setup, report)
    replay_loss(setup, targets, report)
    with torch.enable_grad():
        replay_model(setup, report)
    if not math.isfinite(max(report.worst.values())):
        report.differences.append(Difference("model", None, None, "worst", "non-finite", "finite"))
    return report
