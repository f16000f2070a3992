"""``vnla demo``: the whole pipeline on a fresh synthetic world, one progress line per stage.

make-world -> gen-tasks -> build-com (COM, COM-RO, COM-WS) -> gen-mp (explicit, implicit, NoRoom)
-> train (baseline, COM, explicit and implicit multi-priority; the shipped ``cpu_*`` configs with a
small budget) -> evaluate (each agent on its test seen / unseen tasks, the explicit agent also on
NoRoom MP tasks, teacher and random-walk references) -> report.
Everything goes under ``out``: ``data/`` (the world and its datasets), ``runs/`` and ``reports/``.
``quick`` shrinks every stage (fewer houses, tasks and iterations) to fit a few minutes on two cores.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot


@dataclass(frozen=True)
class DemoSize:
    """How big each stage is."""

    houses: int
    task_scale: float
    mp_eval_size: int
    mp_cap: int
    train_iters: int  # single-goal agents (baseline, COM)
    mp_train_iters: int  # multi-priority agents (episodes up to 60 steps, so each iteration costs more)
    batch_size: int
    eval_seeds: int
    val_max_tasks: int


QUICK = DemoSize(houses=10, task_scale=0.04, mp_eval_size=40, mp_cap=200, train_iters=10, mp_train_iters=10,
                 batch_size=16, eval_seeds=2, val_max_tasks=30)
FULL = DemoSize(houses=16, task_scale=0.08, mp_eval_size=100, mp_cap=400, train_iters=600, mp_train_iters=300,
                batch_size=32, eval_seeds=5, val_max_tasks=60)
FEATURE_DIM = 256  # the cpu_default config's img_feature_size
COM_VARIANTS = ("com", "ro", "ws")
MP_TYPES = ("explicit", "implicit", "noroom")
EVAL_SPLITS = ("test_seen", "test_unseen")
TRAINED = (  # (run name, shipped config)
    ("baseline", "cpu_default"),
    ("com", "cpu_com"),
    ("explicit", "cpu_mp_explicit"),
    ("implicit", "cpu_mp_implicit"),
)


@dataclass
class DemoResult:
    """Where the demo put things and how long each stage took (seconds)."""

    out: Path
    data: Path
    runs: Path
    report_index: Path
    stage_seconds: dict[str, float]


def demo_stages(out: str | Path, quick: bool = False, seed: int = 0) -> list[tuple[str, Callable[[], Any]]]:
    """The demo's stages in order: (progress name, zero-argument function doing the stage)."""
    from vnla_tools.agent.config import load_config
    from vnla_tools.agent.evaluator import DEFAULT_SEEDS, evaluate
    from vnla_tools.agent.trainer import train
    from vnla_tools.com import build_com_files
    from vnla_tools.report.build import build_report
    from vnla_tools.tasks.multipriority import MpOptions, generate_mp
    from vnla_tools.tasks.original import generate_original_tasks, parse_sizes
    from vnla_tools.world.make import make_world

    size = QUICK if quick else FULL
    out = Path(out)
    data, runs = out / "data", out / "runs"
    stages: list[tuple[str, Callable[[], Any]]] = []
    root = DataRoot(data)

    stages.append((f"make-world ({size.houses} houses)",
                   lambda: make_world(data, houses=size.houses, seed=seed, feature_dim=FEATURE_DIM)))
    stages.append((f"gen-tasks (asknav, noroom; scale {size.task_scale})",
                   lambda: generate_original_tasks(root, seed=seed, tasks_per_house=parse_sizes(None, size.task_scale),
                                                   workers=1, progress=False)))
    for variant in COM_VARIANTS:
        stages.append((f"build-com {variant}", lambda v=variant: build_com_files(root, variant=v)))
    for mp_type in MP_TYPES:
        options = MpOptions(task_type=mp_type, seed=seed, cap=size.mp_cap, eval_size=size.mp_eval_size)
        stages.append((f"gen-mp {mp_type}", lambda o=options: generate_mp(root, o, progress=False)))

    def overrides(iters: int) -> dict[str, Any]:
        every = max(1, iters // 3)  # three validations per run
        return {"n_iters": iters, "batch_size": size.batch_size, "log_every": every, "save_every": every,
                "val_max_tasks": size.val_max_tasks, "seed": seed + 1}

    seeds = DEFAULT_SEEDS[: size.eval_seeds]
    for name, config_name in TRAINED:
        iters = size.mp_train_iters if config_name.startswith("cpu_mp_") else size.train_iters
        config = load_config(config_name, overrides(iters))
        run_dir = runs / name
        stages.append((f"train {name} ({config_name}, {iters} iterations, batch {size.batch_size})",
                       lambda c=config, r=run_dir: train(c, root, r, progress=False)))
        for split in EVAL_SPLITS:
            stages.append((f"evaluate {name} on {split} ({len(seeds)} seeds)",
                           lambda c=config, r=run_dir, s=split: evaluate(root, c, split=s, seeds=seeds, run_dir=r,
                                                                         progress=False)))
            if name == "explicit":  # Table 4.4.7: the explicit agent on NoRoom multi-priority tasks
                tasks = root.mp_dir("noroom") / f"noroom_{split}.json"
                stages.append((f"evaluate explicit on NoRoom MP {split}",
                               lambda c=config, r=run_dir, s=split, t=tasks: evaluate(
                                   root, c, split=s, seeds=seeds, run_dir=r, tasks_file=t,
                                   out_dir=r / "eval" / f"noroom_mp_{s}", progress=False)))
    reference_config = load_config("cpu_default", overrides(size.train_iters))
    for policy in ("teacher", "random-walk"):
        for split in EVAL_SPLITS:
            stages.append((f"evaluate {policy} on {split}",
                           lambda s=split, p=policy: evaluate(root, reference_config, split=s, seeds=seeds[:1],
                                                              policy=p, out_dir=runs / p / "eval" / s,
                                                              progress=False)))
    stages.append(("report", lambda: build_report([runs], out / "reports", data=data)))
    return stages


def run_demo(out: str | Path, quick: bool = False, echo: Callable[[str], None] = print, seed: int = 0) -> DemoResult:
    """Run every stage into ``out`` (which must not already hold a demo's ``data/``)."""
    out = Path(out)
    data = out / "data"
    if data.exists() and any(data.iterdir()):
        raise DataError("demo folder already holds a data root; choose an empty --out", path=data)
    stages = demo_stages(out, quick, seed)
    timings: dict[str, float] = {}
    for k, (name, work) in enumerate(stages, start=1):
        started = time.perf_counter()
        echo(f"demo [{k}/{len(stages)}] {name} ...")
        work()
        timings[name] = time.perf_counter() - started
        echo(f"demo [{k}/{len(stages)}] {name}: done in {timings[name]:.1f} s")
    return DemoResult(out, data, out / "runs", out / "reports" / "index.md", timings)
