"""Training and evaluation end to end on a tiny generated world: resume, SIGKILL, DDP, evaluator."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import torch
from agent_world import TINY_CONFIG, make_tiny_root, write_tiny_config

from vnla_tools.agent.checkpoint import load_checkpoint
from vnla_tools.agent.config import load_config
from vnla_tools.agent.evaluator import evaluate
from vnla_tools.agent.trainer import train
from vnla_tools.episodes import EPISODE_SCHEMA
from vnla_tools.errors import DataError

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("agent")
    root = make_tiny_root(folder / "world")
    config_file = write_tiny_config(folder)
    return root, config_file


def weights(path: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(path)["model"]


def test_train_writes_run_folder_and_resume_equals_straight_run(tiny, tmp_path):
    root, config_file = tiny
    config = load_config(config_file)
    straight = train(config, root, tmp_path / "a", progress=False)
    assert straight.iterations == 4
    run = tmp_path / "a"
    for name in ("config.json", "manifest.json", "vocab.txt", "metrics.csv", "checkpoints/last.pt"):
        assert (run / name).exists(), name
    manifest = json.loads((run / "manifest.json").read_text())
    assert set(manifest["data"]["task_files"]) == {"train", "val_seen", "val_unseen"}
    assert len((run / "metrics.csv").read_text().strip().split("\n")) == 3  # header + iterations 2, 4
    assert any((run / "checkpoints").glob("best_*.pt"))
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    assert state["finished"] and state["config"]["hidden_size"] == 16 and state["manifest"]["seed"] == 1
    with pytest.raises(DataError):
        train(config, root, run, progress=False)
    half = load_config(config_file, {"n_iters": 2})
    train(half, root, tmp_path / "b", progress=False)
    resumed = train(load_config(config_file), root, tmp_path / "b", resume=True, progress=False, n_iters=4)
    assert resumed.iterations == 4
    wa, wb = weights(run / "checkpoints" / "last.pt"), weights(tmp_path / "b" / "checkpoints" / "last.pt")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert (tmp_path / "b" / "metrics.csv").read_text().count("\n") == 3


def test_sigkill_then_resume_keeps_last_checkpoint(tiny, tmp_path):
    root, config_file = tiny
    run = tmp_path / "run"
    cmd = [
        sys.executable,
        "-c",
        "import cli; cli.main()",
        "train",
        "--data",
        str(root.path),
        "--config",
        str(config_file),
        "--out",
        str(run),
        "--iters",
        "400",
    ]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = run / "checkpoints" / "last.pt"
    deadline = time.time() + 240
    while not last.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.3)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    state = load_checkpoint(last)  # never torn
    killed_at = state["iteration"]
    assert 2 <= killed_at < 400 and not state.get("finished")
    done = subprocess.run(
        cmd[:-2] + ["--iters", str(killed_at + 2), "--resume"], cwd=REPO, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-2000:]
    final = load_checkpoint(last)
    assert final["finished"] and final["iteration"] == killed_at + 2


def _ddp_worker(rank: int, world: int, port: int, root_path: str, config_file: str, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world))
    torch.set_num_threads(1)
    from torch import distributed as dist

    from vnla_tools.agent.data import AgentData
    from vnla_tools.agent.trainer import Trainer
    from vnla_tools.io.dataroot import DataRoot

    dist.init_process_group("gloo", rank=rank, world_size=world)
    config = load_config(config_file)
    data = AgentData(DataRoot(Path(root_path)), config)
    data.load_scans(["train"])
    trainer = Trainer(config, data, data.build_vocab(), torch.device("cpu"), rank, world)
    before = torch.cat([p.detach().flatten() for p in trainer.model.parameters()]).clone()
    trainer.step()
    after = torch.cat([p.detach().flatten() for p in trainer.model.parameters()])
    gathered = [torch.zeros_like(after) for _ in range(world)]
    dist.all_gather(gathered, after)
    if rank == 0:
        torch.save({"before": before, "gathered": gathered}, out)
    dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_ddp_two_gloo_processes_share_weights_after_a_step(tiny, tmp_path):
    root, config_file = tiny
    out = tmp_path / "ddp.pt"
    port = _free_port()  # a fixed port can still be held by an earlier run
    torch.multiprocessing.spawn(_ddp_worker, args=(2, port, str(root.path), str(config_file), str(out)), nprocs=2)
    result = torch.load(out)
    a, b = result["gathered"]
    assert torch.equal(a, b)
    assert not torch.equal(a, result["before"])


def _ddp_train_worker(rank: int, world: int, port: int, root_path: str, config_file: str, run: str) -> None:
    os.environ.update(
        MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank)
    )
    torch.set_num_threads(1)
    from torch import distributed as dist

    from vnla_tools.io.dataroot import DataRoot

    train(load_config(config_file), DataRoot(Path(root_path)), Path(run), progress=False)
    dist.destroy_process_group()


DDP_ITERS = 12


def test_ddp_two_processes_match_one_process_with_the_same_global_batch(tiny, tmp_path):
    """A 2-process run (gloo) of N iterations validates like a 1-process run of the same global batches.

    Not bit-equal, by construction (docs/agent.md): each rank draws its episodes' help budgets
    from its own generator, and DDP averages the two ranks' per-step mean losses (each rank stops
    when its own half of the batch is done) instead of taking one mean over the whole batch.
    Teacher navigation feedback and no dropout leave those two differences as the only ones.
    """
    root, _ = tiny
    config_file = tmp_path / "ddp.json"
    config_file.write_text(
        json.dumps(
            {
                **TINY_CONFIG,
                "n_iters": DDP_ITERS,
                "log_every": DDP_ITERS,
                "save_every": DDP_ITERS,
                "val_max_tasks": 0,
                "nav_feedback": "teacher",
                "dropout_ratio": 0.0,
            }
        )
    )
    config = load_config(config_file)
    one = train(config, root, tmp_path / "one", progress=False).last_row
    torch.multiprocessing.spawn(
        _ddp_train_worker, args=(2, _free_port(), str(root.path), str(config_file), str(tmp_path / "two")), nprocs=2
    )
    two = dict(zip(*[r.split(",") for r in (tmp_path / "two" / "metrics.csv").read_text().split()[:2]]))
    assert json.loads((tmp_path / "two" / "manifest.json").read_text())["world_size"] == 2
    from vnla_tools.agent.data import AgentData
    from vnla_tools.agent.trainer import Trainer

    data = AgentData(root, config)
    data.load_scans(["train", *config.training.val_splits])
    fresh = Trainer(config, data, data.build_vocab(), torch.device("cpu"))
    for split in config.training.val_splits:
        start = fresh.validate(split)["loss"]
        a, b = float(one[f"{split}_loss"]), float(two[f"{split}_loss"])
        # measured: 0.01 % apart, while another training seed moves the loss by 4-5 %
        assert abs(a - b) < 0.005 * a and abs(a - b) < 0.05 * abs(start - a), (split, start, a, b)
        assert abs(float(one[f"{split}_nav_error"]) - float(two[f"{split}_nav_error"])) < 0.5
        for key in ("success", "oracle"):
            assert abs(float(one[f"{split}_{key}"]) - float(two[f"{split}_{key}"])) <= 0.1


def test_teacher_through_the_evaluator_succeeds_everywhere(tiny, tmp_path):
    root, config_file = tiny
    config = load_config(config_file)
    metrics, out = evaluate(
        root,
        config,
        "test_seen",
        seeds=(123, 435),
        policy="teacher",
        out_dir=tmp_path / "t",
        time_budget="max",
        progress=False,
    )
    assert metrics["success_rate"] == 1.0 and metrics["per_seed"]["435"]["success_rate"] == 1.0
    assert metrics["oracle_rate"] == 1.0 and metrics["nav_error"] == 0.0
    table = pq.read_table(out / "episodes.parquet")
    assert table.schema.equals(EPISODE_SCHEMA)
    assert table.num_rows == 2 * len(json.loads(root.task_file("asknav", "test_seen").read_text()))
    rows = table.to_pylist()
    assert all(len(r["trajectory"]) == len(r["actions"]) + 1 == len(r["step_lengths"]) + 2 - 1 for r in rows)
    assert len({r["task_id"] for r in rows}) == table.num_rows // 2
    walk, _ = evaluate(
        root, config, "test_seen", seeds=(123,), policy="random-walk", out_dir=tmp_path / "w", progress=False
    )
    assert walk["success_rate"] < 1.0
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["policy"] == "teacher" and set(saved["mean"]) >= {
        "success_rate",
        "oracle_rate",
        "room_success_rate",
        "nav_error",
        "length",
        "steps",
    }
    strict, _ = evaluate(
        root,
        config,
        "test_seen",
        seeds=(123,),
        policy="teacher",
        out_dir=tmp_path / "s",
        time_budget="max",
        progress=False,
        comparison="<",
    )
    assert strict["comparison"] == "<" and saved["comparison"] == "<=" and strict["success_rate"] == 1.0  # d = 0 < r


def test_model_evaluation_uses_the_run_and_respects_ask_budget(tiny, tmp_path):
    root, config_file = tiny
    config = load_config(config_file)
    train(config, root, tmp_path / "run", progress=False)
    from vnla_tools.agent.evaluator import run_config

    metrics, out = evaluate(
        root,
        run_config(tmp_path / "run"),
        "test_seen",
        seeds=(123,),
        policy="model",
        run_dir=tmp_path / "run",
        progress=False,
    )
    assert metrics["checkpoint"].endswith("best_val_seen.pt")
    rows = pq.read_table(out / "episodes.parquet").to_pylist()
    assert all(len(r["ask_steps"]) <= r["ask_budget"] for r in rows)
    assert all(len(r["ask_reasons"]) == len(r["ask_steps"]) for r in rows)
    first, _ = evaluate(
        root,
        config,
        "test_seen",
        seeds=(123,),
        policy="model",
        ask_policy="first",
        run_dir=tmp_path / "run",
        out_dir=tmp_path / "f",
        progress=False,
    )
    rows = pq.read_table(tmp_path / "f" / "episodes.parquet").to_pylist()
    assert sum(len(r["ask_steps"]) for r in rows) > 0
    with pytest.raises(DataError):
        evaluate(root, config, "test_seen", policy="model", run_dir=None, progress=False)


def test_pass_one_without_graph_trains_bit_identically(tiny):
    """Pass 1 runs without an autograd graph (it only feeds the detached ask head): same weights as with one."""
    from vnla_tools.agent.data import AgentData
    from vnla_tools.agent.trainer import Trainer

    root, config_file = tiny
    config = load_config(config_file)
    finals = []
    for no_graph in (False, True):
        data = AgentData(root, config)
        data.load_scans(["train"])
        trainer = Trainer(config, data, data.build_vocab(), torch.device("cpu"))
        trainer.model.pass1_no_graph = no_graph
        losses = [trainer.step()["loss"] for _ in range(3)]
        finals.append((losses, {k: v.clone() for k, v in trainer.model.state_dict().items()}))
    assert finals[0][0] == finals[1][0]
    for name, value in finals[0][1].items():
        assert torch.equal(value, finals[1][1][name]), name
