"""Imitation learning with indirect intervention (docs/reference/model_training.md §4, §6), checkpoints and resume.

Run folder layout::

    config.json        resolved config          manifest.json   seed, data manifest, tool version
    vocab.txt          the model's vocabulary   metrics.csv     one row per validation
    checkpoints/{last,best_val_seen,best_val_unseen,best_combined}.pt

Checkpoints are written to a temporary file and renamed, so a kill at any moment leaves the
previous ``last.pt`` intact. ``last.pt`` holds the model, optimizer, iteration, best scores and
every generator's state (data order, env budgets, nav sampling, dropout), so ``--resume``
continues the same run. Under ``torchrun`` the rollout module is wrapped in
DistributedDataParallel; every rank draws the same global batch order and rolls out its share
(every K-th task of the batch a 1-process run would roll out); rank 0 validates and writes.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import distributed as dist

from vnla_tools import __version__
from vnla_tools.agent.accel import (
    AccelOptions,
    autocast,
    compile_decoder,
    device_features,
    flush_denormals,
    grad_scaler,
)
from vnla_tools.agent.checkpoint import build_model, load_checkpoint, save_checkpoint
from vnla_tools.agent.com_module import com_manifest
from vnla_tools.agent.config import AgentConfig
from vnla_tools.agent.data import AgentData
from vnla_tools.agent.env import EnvSettings, EpisodeBatch
from vnla_tools.agent.evaluator import rollout_split, score
from vnla_tools.agent.interrupt import StopRequest, stop_on_signals
from vnla_tools.agent.multipriority import selection_score
from vnla_tools.agent.rollout import Rollout, RolloutMode
from vnla_tools.agent.vocab import Vocab, read_vocab, write_vocab
from vnla_tools.agent.warm_start import warm_start
from vnla_tools.errors import DataError, Interrupted
from vnla_tools.io.atomic import write_json, write_text
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.outputs import check_output_dir
from vnla_tools.metrics import MetricOptions

CHECKPOINT_NAMES = ("last", "best_val_seen", "best_val_unseen", "best_combined")
CSV_FIELDS = ("iteration", "elapsed_s", "lr", "train_loss", "train_nav_loss", "train_ask_loss", "train_success")


class BatchOrder:
    """Shuffled passes over n tasks; batches wrap around with a reshuffle (docs/reference/model_training.md §4)."""

    def __init__(self, n: int, batch_size: int, rng: np.random.Generator) -> None:
        self.n, self.batch_size, self.rng = n, batch_size, rng
        self.order = rng.permutation(n)
        self.pos = 0

    def next(self) -> np.ndarray:
        out = []
        need = self.batch_size
        while need:
            take = self.order[self.pos : self.pos + need]
            out.append(take)
            self.pos += len(take)
            need -= len(take)
            if self.pos >= self.n:
                self.order = self.rng.permutation(self.n)
                self.pos = 0
        return np.concatenate(out)

    def state(self) -> dict[str, Any]:
        return {"order": self.order.tolist(), "pos": self.pos, "rng": self.rng.bit_generator.state}

    def load(self, state: dict[str, Any]) -> None:
        self.order = np.asarray(state["order"], dtype=np.int64)
        self.pos = int(state["pos"])
        self.rng.bit_generator.state = state["rng"]


@dataclass
class Generators:
    """Every randomness source of a training process, each its own seeded generator."""

    order: np.random.Generator
    env: np.random.Generator
    walk: np.random.Generator
    sample: torch.Generator
    dropout: torch.Generator

    @classmethod
    def seeded(cls, seed: int, rank: int, device: torch.device) -> Generators:
        dropout = torch.Generator(device=device)
        dropout.manual_seed(seed * 1000 + rank + 1)
        return cls(
            order=np.random.default_rng([seed, 0, 0]),  # shared: every rank draws the same global batches
            env=np.random.default_rng([seed, rank, 1]),
            walk=np.random.default_rng([seed, rank, 2]),
            sample=torch.Generator().manual_seed(seed * 1000 + rank),
            dropout=dropout,
        )

    def state(self) -> dict[str, Any]:
        return {
            "env": self.env.bit_generator.state,
            "walk": self.walk.bit_generator.state,
            "sample": self.sample.get_state(),
            "dropout": self.dropout.get_state(),
        }

    def load(self, state: dict[str, Any]) -> None:
        self.env.bit_generator.state = state["env"]
        self.walk.bit_generator.state = state["walk"]
        self.sample.set_state(state["sample"])
        self.dropout.set_state(state["dropout"])


@dataclass
class TrainSummary:
    run_dir: Path
    iterations: int
    best: dict[str, float]
    wall_s: float
    last_row: dict[str, Any] = field(default_factory=dict)


class Trainer:
    """One training process: data, model, optimizer, generators; :meth:`step` runs one batch."""

    def __init__(
        self,
        config: AgentConfig,
        data: AgentData,
        vocab: Vocab,
        device: torch.device,
        rank: int = 0,
        world_size: int = 1,
        accel: AccelOptions | None = None,
    ) -> None:
        self.config, self.data, self.vocab, self.device = config, data, vocab, device
        self.rank, self.world_size = rank, world_size
        self.accel = accel or AccelOptions()
        self.accel.check(device)
        seed = config.training.seed
        self.gens = Generators.seeded(seed, rank, device)
        self.model = build_model(config, len(vocab), seed, device, data.root)
        self.model.set_generator(self.gens.dropout)
        self.features = device_features(data.features, data.tables, device, self.accel)
        if self.features is not data.features:
            data.use_features(self.features)  # validation reads the same device-resident table
        if self.accel.compile:
            compile_decoder(self.model)
        self.scaler = grad_scaler(device, self.accel.precision)
        self.rollout = Rollout(self.model, vocab, config)
        self.engine: torch.nn.Module = self.rollout
        if world_size > 1:
            self.engine = torch.nn.parallel.DistributedDataParallel(self.rollout, find_unused_parameters=True)
        self.optimizer = torch.optim.Adam(
            self.model.parameters(), lr=config.training.lr, weight_decay=config.training.weight_decay
        )
        self.settings = EnvSettings.from_config(config)
        self.train_tasks = data.tasks("train")
        self.train_budgets = np.asarray(data.time_budgets(self.train_tasks, "train"))
        self.order = BatchOrder(len(self.train_tasks), config.training.batch_size, self.gens.order)
        self.sim = data.simulator()
        self.iteration = 0
        self.best = {"val_seen": -1.0, "val_unseen": -1.0, "combined": -1.0}
        ask = "learned" if config.asking.ask_baseline == "teacher" else config.asking.ask_baseline
        self.train_mode = RolloutMode(
            "model", ask, train_conditions=True, nav_feedback=config.training.nav_feedback, compute_loss=True
        )
        self.manifest: dict[str, Any] = {}
        self.scoring = config.scoring()

    def lr_at(self, iteration: int) -> float:
        c = self.config
        if iteration < c.training.start_lr_decay:
            return c.training.lr
        return c.training.lr * c.training.lr_decay_rate ** (
            (iteration - c.training.start_lr_decay) // c.training.decay_lr_every + 1
        )

    def step(self) -> dict[str, float]:
        """One batch: rollout with loss, one Adam step. Returns loss parts and batch success."""
        idx = self.order.next()[self.rank :: self.world_size]  # this rank's share of the global batch
        tasks = [self.train_tasks[i] for i in idx]
        batch = EpisodeBatch(self.sim, self.features, tasks, self.train_budgets[idx], self.settings, self.gens.env)
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr_at(self.iteration)
        self.model.train()
        with autocast(self.device, self.accel.precision):
            result = self.engine(batch, self.train_mode, self.gens.sample, self.gens.walk)
        self.optimizer.zero_grad(set_to_none=True)
        if self.scaler is None:
            result.loss.backward()
            self.optimizer.step()
        else:
            self.scaler.scale(result.loss).backward()
            self.scaler.step(self.optimizer)
            self.scaler.update()
        self.iteration += 1
        length = self.config.episode.max_episode_length
        return {
            "loss": float(result.loss.detach()) / length,
            "nav_loss": result.nav_loss / length,
            "ask_loss": result.ask_loss / length,
            "success": float(final_success(batch, self.scoring).mean()),
        }

    def validate(self, split: str) -> dict[str, Any]:
        """Pass (i) training conditions (loss) and pass (ii) test conditions (scored) on ``split``."""
        tasks = self.data.tasks(split)
        cap = self.config.training.val_max_tasks
        if cap and len(tasks) > cap:
            tasks = tasks[:cap]
        seed = self.config.training.seed + self.iteration
        bs = self.config.training.batch_size
        self.model.train()
        with autocast(self.device, self.accel.precision):
            _, loss = rollout_split(self.data, self.rollout, tasks, split, seed, self.train_mode, "model", bs, "train")
            self.model.eval()
            ask = self.train_mode.ask_policy
            rows, _ = rollout_split(self.data, self.rollout, tasks, split, seed, RolloutMode("model", ask), "model", bs)
        metrics = score(rows, self.scoring)
        asks = np.mean([len(r["ask_steps"]) for r in rows])
        nav_error = metrics.get("nav_error", metrics.get("second_nav_error"))  # MP: error at the last subtask
        return {
            "loss": loss,
            "success": selection_score(metrics),
            "oracle": metrics.get("oracle_rate"),
            "nav_error": nav_error,
            "asks": float(asks),
            "num": len(rows),
        }

    # --- checkpoints -----------------------------------------------------------------------

    def state(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "iteration": self.iteration,
            "best": dict(self.best),
            "generators": self.gens.state(),
            "order": self.order.state(),
            "config": self.config.to_dict(),
            "vocab": self.vocab.tokens,
            "version": __version__,
            "manifest": self.manifest,
        }

    def load(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.iteration = int(state["iteration"])
        self.best = dict(state["best"])
        if "generators" in state:  # an imported original checkpoint has none: the run's seeded ones continue
            self.gens.load(state["generators"])
            self.order.load(state["order"])


def final_success(batch: EpisodeBatch, scoring: MetricOptions) -> np.ndarray:
    """Per episode: final recorded viewpoint within the success radius of a goal of its last subtask, all subtasks reached."""
    last = np.array([t[-1] for t in batch.trajectory])
    t = batch.sim.tables
    base = t.pair_base[t.scan_offset[batch.sim.scan_ix] + last]
    goals = batch.goals[batch.rows, batch.n_subtasks - 1]
    dist = np.where(goals >= 0, t.distances_flat[base[:, None] + np.maximum(goals, 0)], np.inf).min(axis=1)
    return scoring.within(dist) & (batch.subtask == batch.n_subtasks - 1)


def _csv_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _write_csv(path: Path, rows: list[dict[str, Any]], fields: Sequence[str]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(fields), extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    write_text(path, buffer.getvalue())


def _distributed(device: str) -> tuple[int, int]:
    """(rank, world size) from torchrun's environment, initialising the process group once.

    Backend: NCCL for ``cuda`` (gloo with ``VNLA_DIST_BACKEND=gloo``), gloo for ``cpu``.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    if not dist.is_initialized():
        backend = "nccl" if device == "cuda" and os.environ.get("VNLA_DIST_BACKEND") != "gloo" else "gloo"
        dist.init_process_group(backend)
    return dist.get_rank(), dist.get_world_size()


def _torch_device(device: str) -> torch.device:
    """The torch device of ``--device`` (under torchrun each rank takes its ``LOCAL_RANK`` GPU)."""
    if device != "cuda":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise DataError("--device cuda but no CUDA device is available", field="device")
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
    return torch.device("cuda", torch.cuda.current_device())


def train(
    config: AgentConfig,
    root: DataRoot,
    run_dir: Path,
    device: str = "cpu",
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    n_iters: int | None = None,
    on_log: Callable[[dict[str, Any]], None] | None = None,
    accel: AccelOptions | None = None,
    tasks_dir: Path | None = None,
) -> TrainSummary:
    """Train a model on ``root`` with ``config`` into ``run_dir`` (see module docstring).

    With ``resume`` the run's saved config is used; ``n_iters`` (if given) extends or shortens it.
    ``accel``: precision, torch.compile and the device-resident feature table (``agent/accel.py``).
    ``tasks_dir`` holds the config's task files instead of the data root. SIGINT or SIGTERM saves
    ``last.pt`` after the current iteration and raises :class:`~vnla_tools.errors.Interrupted`.
    """
    run_dir = Path(run_dir)
    check_output_dir(run_dir, what="run folder")
    flush_denormals()
    dev = _torch_device(device)
    rank, world = _distributed(device)
    ckpt_dir = run_dir / "checkpoints"
    last_path = ckpt_dir / "last.pt"
    state = None
    if resume:
        state = load_checkpoint(last_path)
        config = AgentConfig.from_dict(state["config"], last_path)
        if n_iters is not None:
            config = config.replace(n_iters=n_iters)
    elif last_path.exists() and not force:
        raise DataError(
            "run folder already holds a run; use --resume to continue it or --force to start over", path=run_dir
        )
    data = AgentData(root, config, tasks_dir=tasks_dir)
    splits = ["train"] + list(config.training.val_splits)
    data.load_scans(splits)
    vocab = read_vocab(run_dir / "vocab.txt") if resume else data.build_vocab()
    trainer = Trainer(config, data, vocab, dev, rank, world, accel)
    trainer.manifest = {
        "seed": config.training.seed,
        "tool_version": __version__,
        "data": data.manifest(splits),
        "world_size": world,
    }
    if not trainer.accel.is_default():
        trainer.manifest["accel"] = trainer.accel.manifest()
    trainer.manifest.update(com_manifest(trainer.model))
    if state is not None:
        trainer.load(state)
    elif config.training.init_from is not None:
        trainer.manifest.update(warm_start(trainer.model, config, vocab.tokens, Path(config.training.init_from)))
    csv_path = run_dir / "metrics.csv"
    fields = list(CSV_FIELDS) + [
        f"{s}_{k}" for s in config.training.val_splits for k in ("loss", "success", "oracle", "nav_error", "asks")
    ]
    log_rows = [r for r in _csv_rows(csv_path) if int(r["iteration"]) <= trainer.iteration] if resume else []
    if rank == 0:
        run_dir.mkdir(parents=True, exist_ok=True)
        if not resume:
            write_json(run_dir / "config.json", config.to_dict())
            write_vocab(vocab, run_dir / "vocab.txt")
            write_json(run_dir / "manifest.json", trainer.manifest)
        _write_csv(csv_path, log_rows, fields)
    writer = _tensorboard(run_dir) if rank == 0 else None
    start = time.perf_counter()
    elapsed0 = float(log_rows[-1]["elapsed_s"]) if log_rows else 0.0
    running: dict[str, float] = dict(state.get("running", {})) if state is not None else {}
    bar = _progress(config.training.n_iters, trainer.iteration, enabled=progress and rank == 0)
    with stop_on_signals(enabled=world == 1) as stop:
        hint = f"vnla train --data {root.path} --out {run_dir}" + (f" --tasks {tasks_dir}" if tasks_dir else "")
        _loop(
            trainer,
            config,
            running,
            bar,
            stop,
            log_rows,
            csv_path,
            fields,
            ckpt_dir,
            last_path,
            writer,
            on_log,
            elapsed0,
            start,
            rank,
            world,
            f"{hint} --resume",
        )
    bar.close()
    if rank == 0:
        state = trainer.state()
        state["finished"] = True
        save_checkpoint(state, last_path)
    return TrainSummary(
        run_dir, trainer.iteration, dict(trainer.best), time.perf_counter() - start, log_rows[-1] if log_rows else {}
    )


def _loop(
    trainer: Trainer,
    config: AgentConfig,
    running: dict[str, float],
    bar: Any,
    stop: StopRequest,
    log_rows: list[dict[str, Any]],
    csv_path: Path,
    fields: Sequence[str],
    ckpt_dir: Path,
    last_path: Path,
    writer: Any,
    on_log: Callable[[dict[str, Any]], None] | None,
    elapsed0: float,
    start: float,
    rank: int,
    world: int,
    resume_command: str,
) -> None:
    """The training iterations; ``running`` (the train columns' sums since the last log row) is saved
    with ``last.pt`` so that a resumed run logs the same rows."""
    while trainer.iteration < config.training.n_iters:
        parts = trainer.step()
        for key, value in parts.items():
            running[key] = running.get(key, 0.0) + value
        running["n"] = running.get("n", 0.0) + 1
        bar.update(1)
        bar.set_postfix(
            loss=f"{running['loss'] / running['n']:.3f}", success=f"{running['success'] / running['n']:.2f}"
        )
        it = trainer.iteration
        log_now = it % config.training.log_every == 0 or it == config.training.n_iters
        save_now = it % config.training.save_every == 0 or it == config.training.n_iters
        if log_now and rank == 0:
            n = running.pop("n")
            row: dict[str, Any] = {
                "iteration": it,
                "elapsed_s": round(elapsed0 + time.perf_counter() - start, 3),
                "lr": trainer.lr_at(it - 1),
                **{f"train_{k}": running[k] / n for k in ("loss", "nav_loss", "ask_loss", "success")},
            }
            running = {}
            scores = {}
            for split in config.training.val_splits:
                result = trainer.validate(split)
                scores[split] = result
                row.update({f"{split}_{k}": v for k, v in result.items() if k != "num"})
            _select_best(trainer, scores, ckpt_dir)
            log_rows.append(row)
            _write_csv(csv_path, log_rows, fields)
            if writer is not None:
                for key, value in row.items():
                    if key != "iteration" and isinstance(value, (int, float)):
                        writer.add_scalar(key, value, it)
            if on_log is not None:
                on_log(row)
        elif log_now:
            running = {}
        if (save_now or stop) and rank == 0:
            save_checkpoint({**trainer.state(), "running": dict(running)}, last_path)
        if world > 1:
            dist.barrier()
        if stop and trainer.iteration < config.training.n_iters:
            bar.close()
            raise Interrupted(
                f"train stopped by {stop.signal_name} at iteration {it} of {config.training.n_iters}; checkpoint saved to "
                f"{last_path}; continue with `{resume_command}`"
            )


def _select_best(trainer: Trainer, scores: dict[str, dict[str, float]], ckpt_dir: Path) -> None:
    """Best checkpoints by validation success, strictly greater than the best so far (all start at −1)."""
    candidates = {split: result["success"] for split, result in scores.items()}
    total = sum(r["num"] for r in scores.values())
    if total:
        candidates["combined"] = sum(r["success"] * r["num"] for r in scores.values()) / total
    for key, value in candidates.items():
        if isinstance(value, float) and not math.isnan(value) and value > trainer.best.get(key, -1.0):
            trainer.best[key] = value
            save_checkpoint(trainer.state(), ckpt_dir / f"best_{key}.pt")


def _tensorboard(run_dir: Path) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(run_dir / "tensorboard"))


def _progress(total: int, initial: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, desc="train", dynamic_ncols=True)
