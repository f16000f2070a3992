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

:func:`train` composes the parts: :func:`setup_process` (device, process group), :func:`open_run`
(resume or refuse), :func:`build_trainer` (data, model, optimizer, resumed state or warm start),
:func:`write_run_files`, :class:`MetricsLog` (metrics.csv, TensorBoard, callback) and
:class:`TrainingRun` (the loop: steps, validation and best checkpoints, ``last.pt``, the stop on a signal).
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
    flushed_denormals,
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


@flushed_denormals()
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
    folder = RunFolder(Path(run_dir))
    check_output_dir(folder.path, what="run folder")
    dev, rank, world = setup_process(device)
    config, state = open_run(config, folder, resume, force, n_iters)
    trainer = build_trainer(config, root, folder, state, dev, rank, world, accel, tasks_dir)
    if rank == 0:
        write_run_files(folder, trainer, resume)
    log = MetricsLog.open(folder, config, trainer.iteration if resume else None, rank, on_log)
    running: dict[str, float] = dict(state.get("running", {})) if state is not None else {}
    run = TrainingRun(trainer, folder, log, running, progress, _resume_command(root, folder.path, tasks_dir))
    with stop_on_signals(enabled=world == 1) as stop:
        run.loop(stop)
    return run.finish()


@dataclass(frozen=True)
class RunFolder:
    """The paths of a run folder (module docstring)."""

    path: Path

    @property
    def checkpoints(self) -> Path:
        return self.path / "checkpoints"

    @property
    def last(self) -> Path:
        return self.checkpoints / "last.pt"

    @property
    def metrics(self) -> Path:
        return self.path / "metrics.csv"


def setup_process(device: str) -> tuple[torch.device, int, int]:
    """The torch device of ``--device``, then (rank, world size), joining torchrun's process group.

    Every seed is drawn later from the config's seed and the rank (:meth:`Generators.seeded`).
    """
    dev = _torch_device(device)
    rank, world = _distributed(device)
    return dev, rank, world


def open_run(
    config: AgentConfig, folder: RunFolder, resume: bool, force: bool, n_iters: int | None
) -> tuple[AgentConfig, dict[str, Any] | None]:
    """The config to train and, with ``resume``, the saved ``last.pt`` state (whose config wins; ``n_iters``
    overrides its length); without ``resume`` or ``force`` a folder that holds a run is refused."""
    if resume:
        state = load_checkpoint(folder.last)
        config = AgentConfig.from_dict(state["config"], folder.last)
        if n_iters is not None:
            config = config.replace(n_iters=n_iters)
        return config, state
    if folder.last.exists() and not force:
        raise DataError(
            "run folder already holds a run; use --resume to continue it or --force to start over", path=folder.path
        )
    return config, None


def build_trainer(
    config: AgentConfig,
    root: DataRoot,
    folder: RunFolder,
    state: dict[str, Any] | None,
    dev: torch.device,
    rank: int,
    world: int,
    accel: AccelOptions | None,
    tasks_dir: Path | None,
) -> Trainer:
    """Data, vocabulary (the run's own on resume), model and optimizer with the run manifest; then the
    resumed ``state`` loaded, or else the ``init_from`` warm start applied."""
    data = AgentData(root, config, tasks_dir=tasks_dir)
    splits = ["train"] + list(config.training.val_splits)
    data.load_scans(splits)
    vocab = read_vocab(folder.path / "vocab.txt") if state is not None else data.build_vocab()
    trainer = Trainer(config, data, vocab, dev, rank, world, accel)
    trainer.manifest = run_manifest(trainer, splits)
    if state is not None:
        trainer.load(state)
    elif config.training.init_from is not None:
        trainer.manifest.update(warm_start(trainer.model, config, vocab.tokens, Path(config.training.init_from)))
    return trainer


def run_manifest(trainer: Trainer, splits: Sequence[str]) -> dict[str, Any]:
    """manifest.json: seed, tool version, data manifest of ``splits``, world size, accelerator options, COM module."""
    manifest: dict[str, Any] = {
        "seed": trainer.config.training.seed,
        "tool_version": __version__,
        "data": trainer.data.manifest(list(splits)),
        "world_size": trainer.world_size,
    }
    if not trainer.accel.is_default():
        manifest["accel"] = trainer.accel.manifest()
    manifest.update(com_manifest(trainer.model))
    return manifest


def write_run_files(folder: RunFolder, trainer: Trainer, resume: bool) -> None:
    """Create the run folder; a new run also writes config.json, vocab.txt and manifest.json (rank 0 only)."""
    folder.path.mkdir(parents=True, exist_ok=True)
    if not resume:
        write_json(folder.path / "config.json", trainer.config.to_dict())
        write_vocab(trainer.vocab, folder.path / "vocab.txt")
        write_json(folder.path / "manifest.json", trainer.manifest)


def _resume_command(root: DataRoot, run_dir: Path, tasks_dir: Path | None) -> str:
    """The command line that continues this run, for the interrupt message."""
    hint = f"vnla train --data {root.path} --out {run_dir}" + (f" --tasks {tasks_dir}" if tasks_dir else "")
    return f"{hint} --resume"


class MetricsLog:
    """The rows of metrics.csv (one per validation), mirrored to TensorBoard and the ``on_log`` callback."""

    def __init__(
        self,
        path: Path,
        fields: Sequence[str],
        rows: list[dict[str, Any]],
        writer: Any,
        on_log: Callable[[dict[str, Any]], None] | None,
    ) -> None:
        self.path, self.fields, self.rows, self.writer, self.on_log = path, fields, rows, writer, on_log

    @classmethod
    def open(
        cls,
        folder: RunFolder,
        config: AgentConfig,
        resume_at: int | None,
        rank: int,
        on_log: Callable[[dict[str, Any]], None] | None,
    ) -> MetricsLog:
        """The log of ``folder``: on resume (``resume_at``, the checkpoint's iteration) the rows up to it are
        kept, else none; rank 0 rewrites the file with them and opens TensorBoard."""
        fields = list(CSV_FIELDS) + [
            f"{s}_{k}" for s in config.training.val_splits for k in ("loss", "success", "oracle", "nav_error", "asks")
        ]
        rows = [] if resume_at is None else [r for r in _csv_rows(folder.metrics) if int(r["iteration"]) <= resume_at]
        if rank == 0:
            _write_csv(folder.metrics, rows, fields)
        return cls(folder.metrics, fields, rows, _tensorboard(folder.path) if rank == 0 else None, on_log)

    @property
    def elapsed_s(self) -> float:
        """Training seconds already logged (the last row's ``elapsed_s``; 0 for a new run)."""
        return float(self.rows[-1]["elapsed_s"]) if self.rows else 0.0

    @property
    def last_row(self) -> dict[str, Any]:
        return self.rows[-1] if self.rows else {}

    def append(self, row: dict[str, Any]) -> None:
        """Add ``row`` and rewrite metrics.csv; TensorBoard scalars; the callback."""
        self.rows.append(row)
        _write_csv(self.path, self.rows, self.fields)
        if self.writer is not None:
            for key, value in row.items():
                if key != "iteration" and isinstance(value, (int, float)):
                    self.writer.add_scalar(key, value, row["iteration"])
        if self.on_log is not None:
            self.on_log(row)


class TrainingRun:
    """The loop of :func:`train`: the trainer, its log, the train columns' sums since the last log row
    (``running``, saved with ``last.pt`` so that a resumed run logs the same rows), clock and progress bar."""

    def __init__(
        self,
        trainer: Trainer,
        folder: RunFolder,
        log: MetricsLog,
        running: dict[str, float],
        progress: bool,
        resume_command: str,
    ) -> None:
        self.trainer, self.folder, self.log, self.running = trainer, folder, log, running
        self.resume_command = resume_command
        self.n_iters = trainer.config.training.n_iters
        self.start = time.perf_counter()
        self.elapsed0 = log.elapsed_s
        self.bar = _progress(self.n_iters, trainer.iteration, enabled=progress and trainer.rank == 0)

    def loop(self, stop: StopRequest) -> None:
        """Iterate up to ``n_iters``: step, log and validate when due, checkpoint when due or asked to stop."""
        training = self.trainer.config.training
        while self.trainer.iteration < self.n_iters:
            self.iterate()
            it = self.trainer.iteration
            if it % training.log_every == 0 or it == self.n_iters:
                self.log_row(it)
            if (it % training.save_every == 0 or it == self.n_iters or stop) and self.trainer.rank == 0:
                self.save_last()
            if self.trainer.world_size > 1:
                dist.barrier()
            self.stop_if_requested(stop, it)

    def iterate(self) -> None:
        """One training step; its loss parts added to the running sums; the progress bar advanced."""
        for key, value in self.trainer.step().items():
            self.running[key] = self.running.get(key, 0.0) + value
        self.running["n"] = self.running.get("n", 0.0) + 1
        self.bar.update(1)
        self.bar.set_postfix(
            loss=f"{self.running['loss'] / self.running['n']:.3f}",
            success=f"{self.running['success'] / self.running['n']:.2f}",
        )

    def log_row(self, it: int) -> None:
        """Rank 0: the row of iteration ``it`` (train means since the last row, then every validation split),
        the best checkpoints updated, the row logged. Every rank restarts the running sums."""
        if self.trainer.rank != 0:
            self.running = {}
            return
        n = self.running.pop("n")
        row: dict[str, Any] = {
            "iteration": it,
            "elapsed_s": round(self.elapsed0 + time.perf_counter() - self.start, 3),
            "lr": self.trainer.lr_at(it - 1),
            **{f"train_{k}": self.running[k] / n for k in ("loss", "nav_loss", "ask_loss", "success")},
        }
        self.running = {}
        scores = {}
        for split in self.trainer.config.training.val_splits:
            result = self.trainer.validate(split)
            scores[split] = result
            row.update({f"{split}_{k}": v for k, v in result.items() if k != "num"})
        _select_best(self.trainer, scores, self.folder.checkpoints)
        self.log.append(row)

    def save_last(self) -> None:
        """``last.pt``: the trainer's state with the running sums."""
        save_checkpoint({**self.trainer.state(), "running": dict(self.running)}, self.folder.last)

    def stop_if_requested(self, stop: StopRequest, it: int) -> None:
        """After SIGINT or SIGTERM (``last.pt`` just saved) and before the last iteration: close the bar and
        raise :class:`~vnla_tools.errors.Interrupted` naming the checkpoint and the command that resumes."""
        if stop and self.trainer.iteration < self.n_iters:
            self.bar.close()
            raise Interrupted(
                f"train stopped by {stop.signal_name} at iteration {it} of {self.n_iters}; checkpoint saved to "
                f"{self.folder.last}; continue with `{self.resume_command}`"
            )

    def finish(self) -> TrainSummary:
        """Close the bar; rank 0 saves ``last.pt`` marked finished; the run's summary."""
        self.bar.close()
        trainer = self.trainer
        if trainer.rank == 0:
            state = trainer.state()
            state["finished"] = True
            save_checkpoint(state, self.folder.last)
        return TrainSummary(
            self.folder.path, trainer.iteration, dict(trainer.best), time.perf_counter() - self.start, self.log.last_row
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
