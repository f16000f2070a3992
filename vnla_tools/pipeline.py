"""``vnla demo``: the whole pipeline on a fresh synthetic world, one progress line per stage.

The one module that drives every stage, so it sits above the agent and the report.

make-world -> gen-tasks -> build-com (COM, COM-RO, COM-WS) -> gen-mp (explicit, implicit, NoRoom)
-> train (the baseline, then the COM and the explicit and implicit multi-priority agents side by
side, warm-started from it; the shipped ``cpu_*`` configs with a small budget) -> evaluate (each agent on its test seen / unseen tasks, the explicit agent also on
NoRoom MP tasks, teacher and random-walk references) -> report, led by the table of the demo's
learning targets (``vnla_tools.report.targets``).
Everything goes under ``out``: ``data/`` (the world and its datasets), ``runs/`` and ``reports/``.
``quick`` shrinks every stage (fewer houses, tasks and iterations) to fit a few minutes on two cores.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.outputs import check_output_dir
from vnla_tools.threads import apply_inherited_policy

if TYPE_CHECKING:
    from vnla_tools.agent.config import AgentConfig


@dataclass(frozen=True)
class DemoSize:
    """How big each stage is."""

    houses: int
    task_scale: float
    mp_eval_size: int
    mp_cap: int
    train_iters: int  # the baseline
    warm_train_iters: int  # the agents that start from the trained baseline: COM and multi-priority
    batch_size: int
    eval_seeds: int
    val_max_tasks: int
    warm_start: bool  # the COM and multi-priority agents start from the trained baseline (init_from)
    maps_per_outcome: int  # episode maps per run in the report: this many successes and failures


QUICK = DemoSize(
    houses=10,
    task_scale=0.04,
    mp_eval_size=40,
    mp_cap=200,
    train_iters=10,
    warm_train_iters=10,
    batch_size=16,
    eval_seeds=2,
    val_max_tasks=30,
    warm_start=True,
    maps_per_outcome=1,
)
FULL = DemoSize(
    houses=20,
    task_scale=0.1,
    mp_eval_size=100,
    mp_cap=400,
    train_iters=900,
    warm_train_iters=400,
    batch_size=32,
    eval_seeds=5,
    val_max_tasks=60,
    warm_start=True,
    maps_per_outcome=2,
)
FEATURE_DIM = 256  # the cpu_default config's img_feature_size
COM_VARIANTS = ("com", "ro", "ws")
MP_TYPES = ("explicit", "implicit", "noroom")
EVAL_SPLITS = ("test_seen", "test_unseen")
# (run name, shipped config); each group trains side by side, the multi-priority agents from the baseline
BASELINE = (("baseline", "cpu_default"),)
FROM_BASELINE = (("com", "cpu_com"), ("explicit", "cpu_mp_explicit"), ("implicit", "cpu_mp_implicit"))


@dataclass(frozen=True)
class TargetSummary:
    """How many of the demo's learning targets hold on both test splits."""

    met: int
    total: int


@dataclass
class DemoResult:
    """Where the demo put things and how long each stage took (seconds)."""

    out: Path
    data: Path
    runs: Path
    report_index: Path
    stage_seconds: dict[str, float]
    wall_s: float  # the whole demo (side-by-side stages overlap, so less than the stages' sum)
    targets: TargetSummary | None = None  # the report's table of learning targets


@dataclass(frozen=True)
class Stage:
    """One step of the demo: a progress name and a zero-argument call of a library function.

    Stages with the same ``side_by_side`` tag that follow each other run at the same time, one
    process each (``work`` is then a picklable ``functools.partial``).
    """

    name: str
    work: Callable[[], Any]
    side_by_side: str | None = None


def demo_stages(out: str | Path, quick: bool = False, seed: int = 0) -> list[Stage]:
    """The demo's stages in order (planning only: nothing is run or written)."""
    from vnla_tools.agent.config import load_config
    from vnla_tools.agent.evaluator import DEFAULT_SEEDS, evaluate
    from vnla_tools.agent.trainer import train
    from vnla_tools.com import build_com_files
    from vnla_tools.tasks.multipriority import MpOptions, generate_mp
    from vnla_tools.tasks.original import generate_original_tasks, parse_sizes
    from vnla_tools.world.make import make_world

    size = QUICK if quick else FULL
    out = Path(out)
    data, runs = out / "data", out / "runs"
    root = DataRoot(data)
    stages = [
        Stage(
            f"make-world ({size.houses} houses)",
            partial(make_world, data, houses=size.houses, seed=seed, feature_dim=FEATURE_DIM),
        ),
        Stage(
            f"gen-tasks (asknav, noroom; scale {size.task_scale})",
            partial(
                generate_original_tasks,
                root,
                seed=seed,
                tasks_per_house=parse_sizes(None, size.task_scale),
                workers=1,
                progress=False,
            ),
        ),
    ]
    stages += [Stage(f"build-com {v}", partial(build_com_files, root, variant=v)) for v in COM_VARIANTS]
    stages += [
        Stage(
            f"gen-mp {t}",
            partial(
                generate_mp,
                root,
                MpOptions(task_type=t, seed=seed, cap=size.mp_cap, eval_size=size.mp_eval_size),
                progress=False,
            ),
        )
        for t in MP_TYPES
    ]
    seeds = DEFAULT_SEEDS[: size.eval_seeds]

    def config_of(config_name: str) -> AgentConfig:
        warm = config_name != BASELINE[0][1]
        iters = size.warm_train_iters if warm else size.train_iters
        every = max(1, iters // 3)  # three validations per run
        overrides: dict[str, Any] = {
            "n_iters": iters,
            "batch_size": size.batch_size,
            "log_every": every,
            "save_every": every,
            "val_max_tasks": size.val_max_tasks,
            "seed": seed + 1,
        }
        if warm and size.warm_start:
            overrides["init_from"] = str((runs / "baseline").resolve())
        return load_config(config_name, overrides)

    def evaluations(name: str, config: AgentConfig) -> list[Stage]:
        found = []
        run_dir = runs / name
        for split in EVAL_SPLITS:
            found.append(
                Stage(
                    f"evaluate {name} on {split} ({len(seeds)} seeds)",
                    partial(evaluate, root, config, split=split, seeds=seeds, run_dir=run_dir, progress=False),
                )
            )
            if name == "baseline":  # the same model with asks off: what asking adds
                found.append(
                    Stage(
                        f"evaluate baseline on {split}, asks off",
                        partial(
                            evaluate,
                            root,
                            config,
                            split=split,
                            seeds=seeds,
                            run_dir=run_dir,
                            ask_policy="none",
                            out_dir=run_dir / "eval" / f"{split}_no_ask",
                            progress=False,
                        ),
                    )
                )
            if name == "explicit":  # Table 4.4.7: the explicit agent on NoRoom multi-priority tasks
                tasks = root.mp_dir("noroom") / f"noroom_{split}.json"
                found.append(
                    Stage(
                        f"evaluate explicit on NoRoom MP {split}",
                        partial(
                            evaluate,
                            root,
                            config,
                            split=split,
                            seeds=seeds,
                            run_dir=run_dir,
                            tasks_file=tasks,
                            out_dir=run_dir / "eval" / f"noroom_mp_{split}",
                            progress=False,
                        ),
                    )
                )
        return found

    for group, trained in enumerate((BASELINE, FROM_BASELINE)):
        configs = {name: config_of(config_name) for name, config_name in trained}
        for name, config_name in trained:
            config = configs[name]
            stages.append(
                Stage(
                    f"train {name} ({config_name}, {config.training.n_iters} iterations, batch "
                    f"{config.training.batch_size}{', from baseline' if config.training.init_from else ''})",
                    partial(train, config, root, runs / name, progress=False),
                    side_by_side=f"train{group}",
                )
            )
        for name, _ in trained:
            stages += evaluations(name, configs[name])
    reference_config = config_of("cpu_default")
    for policy in ("teacher", "random-walk"):
        for split in EVAL_SPLITS:
            stages.append(
                Stage(
                    f"evaluate {policy} on {split}",
                    partial(
                        evaluate,
                        root,
                        reference_config,
                        split=split,
                        seeds=seeds[:1],
                        policy=policy,
                        out_dir=runs / policy / "eval" / split,
                        progress=False,
                    ),
                )
            )
    for split in EVAL_SPLITS:  # the reference for the explicit agent's NoRoom transfer
        stages.append(
            Stage(
                f"evaluate random-walk on NoRoom MP {split}",
                partial(
                    evaluate,
                    root,
                    config_of("cpu_mp_explicit"),
                    split=split,
                    seeds=seeds[:1],
                    policy="random-walk",
                    tasks_file=root.mp_dir("noroom") / f"noroom_{split}.json",
                    out_dir=runs / "random-walk" / "eval" / f"noroom_mp_{split}",
                    progress=False,
                ),
            )
        )
    stages.append(Stage("report", partial(report_with_targets, runs, out / "reports", data, size.maps_per_outcome)))
    return stages


def report_with_targets(runs: Path, out: Path, data: Path, maps_per_outcome: int = 2) -> TargetSummary:
    """The report of every run, led by the table of the demo's learning targets; returns how many are met."""
    from vnla_tools.report.build import build_report
    from vnla_tools.report.targets import demo_targets, targets_met

    table = demo_targets(runs)
    build_report([runs], out, data=data, maps_per_outcome=maps_per_outcome, lead_tables=[table])
    met, total = targets_met(table)
    return TargetSummary(met, total)


def _batches(stages: list[Stage]) -> list[list[Stage]]:
    """Consecutive stages grouped: one list per side-by-side group, one per lone stage."""
    batches: list[list[Stage]] = []
    for stage in stages:
        if stage.side_by_side is not None and batches and batches[-1][0].side_by_side == stage.side_by_side:
            batches[-1].append(stage)
        else:
            batches.append([stage])
    return batches


def _timed(work: Callable[[], Any]) -> tuple[float, Any]:
    started = time.perf_counter()
    value = work()
    return time.perf_counter() - started, value


def run_demo(
    out: str | Path, quick: bool = False, echo: Callable[[str], None] = print, seed: int = 0, workers: int = 2
) -> DemoResult:
    """Run every stage into ``out`` (which must not already hold a demo's ``data/``).

    Side-by-side stages (the trainings) run in up to ``workers`` processes, each under this process's
    thread policy (``vnla_tools.threads``).
    """
    out = Path(out)
    check_output_dir(out, what="demo folder")
    data = out / "data"
    if data.exists() and any(data.iterdir()):
        raise DataError("demo folder already holds a data root; choose an empty --out", path=data)
    stages = demo_stages(out, quick, seed)
    number = {id(stage): k for k, stage in enumerate(stages, start=1)}
    timings: dict[str, float] = {}
    targets: TargetSummary | None = None
    started = time.perf_counter()

    def done(stage: Stage, timed: tuple[float, Any]) -> None:
        nonlocal targets
        seconds, value = timed
        timings[stage.name] = seconds
        if isinstance(value, TargetSummary):
            targets = value
        echo(f"demo [{number[id(stage)]}/{len(stages)}] {stage.name}: done in {seconds:.1f} s")

    for batch in _batches(stages):
        for stage in batch:
            echo(f"demo [{number[id(stage)]}/{len(stages)}] {stage.name} ...")
        if len(batch) == 1 or workers == 1:
            for stage in batch:
                done(stage, _timed(stage.work))
            continue
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=min(workers, len(batch)), mp_context=context, initializer=apply_inherited_policy
        ) as pool:
            futures = {pool.submit(_timed, stage.work): stage for stage in batch}
            for future in as_completed(futures):
                done(futures[future], future.result())
    wall = time.perf_counter() - started
    return DemoResult(out, data, out / "runs", out / "reports" / "index.md", timings, wall, targets)
