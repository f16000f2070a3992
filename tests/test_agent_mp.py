"""Multi-priority agent: task files, N subtasks, teacher through the evaluator, implicit step savings, training."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from agent_world import TINY_CONFIG, make_tiny_root

from vnla_tools.agent.config import load_config
from vnla_tools.agent.data import AgentData
from vnla_tools.agent.evaluator import evaluate
from vnla_tools.agent.multipriority import check_mp_tasks, file_task_kind, mp_task_file, ordered_completion
from vnla_tools.agent.tasks import load_tasks
from vnla_tools.errors import DataError
from vnla_tools.metrics import MetricOptions, per_episode
from vnla_tools.nav.actions import FIRST_GOAL
from vnla_tools.tasks.multipriority import MpOptions, generate_mp

MP_NAV_CLASSES = [0, 1, 2, 3, 4, 5, 8]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = make_tiny_root(tmp_path_factory.mktemp("mp_world") / "root")
    generate_mp(root, MpOptions(task_type="explicit", cap=40, eval_size=12), progress=False)
    generate_mp(root, MpOptions(task_type="implicit", cap=40, eval_size=12), progress=False)
    generate_mp(root, MpOptions(task_type="explicit", n_subtasks=3, cap=20, eval_size=8), progress=False)
    generate_mp(root, MpOptions(task_type="implicit", n_subtasks=3, cap=40, eval_size=12), progress=False)
    return root


def mp_config(tmp_path, folder: str, **extra):
    length = 90 if folder.endswith("_3") else 60
    path = tmp_path / f"tiny_mp_{folder}.json"
    values = {**TINY_CONFIG, "mp_tasks": folder, "max_episode_length": length, "nav_classes": MP_NAV_CLASSES, **extra}
    path.write_text(json.dumps(values))
    return load_config(path)


def teacher_run(root, tmp_path, folder, **extra):
    config = mp_config(tmp_path, folder, **extra)
    out = tmp_path / f"eval_{folder}_{extra.get('first_goal', 'intent')}"
    metrics, _ = evaluate(
        root, config, split="test_seen", seeds=[123], policy="teacher", out_dir=out, time_budget="max", progress=False
    )
    return metrics, pd.read_parquet(out / "episodes.parquet")


@pytest.mark.parametrize(
    "folder, task_type, n_sub",
    [
        ("explicit", "explicit", 2),
        ("implicit", "implicit", 2),
        ("explicit_3", "explicit", 3),
        ("implicit_3", "implicit", 3),
    ],
)
def test_teacher_completes_every_subtask_through_the_evaluator(root, tmp_path, folder, task_type, n_sub):
    metrics, episodes = teacher_run(root, tmp_path, folder)
    assert metrics["num"] == len(load_tasks(mp_task_file(root, folder, "test_seen"))) > 0
    assert metrics["task_type"] == task_type
    assert metrics["task_success_rate"] == metrics["both_succeed_rate"] == 1.0
    assert metrics["first_success_rate"] == metrics["second_success_rate"] == 1.0
    assert metrics["progress"] == 1.0
    assert (episodes["n_subtasks"] == n_sub).all()
    completion = np.stack(episodes["subtask_completion"].to_numpy())
    assert completion.shape == (len(episodes), n_sub) and (completion >= 0).all()
    assert (np.diff(completion, axis=1) > 0).all()  # subtasks completed in priority order
    # intent: one <first_goal> no-op per non-final subtask, executed on arrival
    marks = episodes["actions"].apply(lambda a: int(np.sum(np.asarray(a) == FIRST_GOAL)))
    assert (marks == n_sub - 1).all()


def test_teacher_trajectories_match_the_generator(root, tmp_path):
    """The teacher's executed actions equal the generator's trajectories in length (both stops counted)."""
    _, episodes = teacher_run(root, tmp_path, "explicit")
    items = {str(t.instr_id): t for t in load_tasks(mp_task_file(root, "explicit", "test_seen"))}
    single = [r for r in episodes.itertuples() if len(items[r.task_id].traj_lengths) == 1]
    assert single
    for row in single:
        assert len(row.actions) == items[row.task_id].traj_lengths[0]


@pytest.mark.parametrize("folder", ["implicit", "implicit_3"])
def test_implicit_teacher_step_savings_equal_long_path_minus_its_steps(root, tmp_path, folder):
    """Generator/evaluator consistency: per task, savings = (long_path_length - (N - 1)) - steps, steps = short_path_length."""
    metrics, episodes = teacher_run(root, tmp_path, folder)
    scored = per_episode(episodes)
    steps = scored["steps"].to_numpy()
    drop = episodes["n_subtasks"].to_numpy() - 1  # every teacher stop but the last
    assert (
        steps == episodes["short_path_length"].to_numpy()
    ).all()  # the marker costs a step like the generator's stop
    savings = scored["long_steps"].to_numpy() - steps
    assert (savings == episodes["long_path_length"].to_numpy() - drop - steps).all()
    assert (savings > 0).all()
    assert metrics["successful_step_savings"] == pytest.approx(savings.mean())
    assert metrics["wrong_order_success_rate"] == 0.0
    assert metrics["correct_and_wrong_order_success_rate"] == 1.0
    # compat (the MP code): no marker step, so savings are exactly long - short
    compat, episodes_c = teacher_run(root, tmp_path, folder, first_goal="compat", nav_classes=[0, 1, 2, 3, 4, 5, 6])
    steps_c = per_episode(episodes_c)["steps"].to_numpy()
    assert compat["task_success_rate"] == 1.0
    assert (steps_c == episodes_c["short_path_length"].to_numpy() - drop).all()
    assert compat["successful_step_savings"] == pytest.approx(
        (episodes_c["long_path_length"] - episodes_c["short_path_length"]).mean()
    )


def test_random_walk_runs_on_mp_tasks(root, tmp_path):
    config = mp_config(tmp_path, "explicit")
    metrics, _ = evaluate(
        root, config, split="test_seen", seeds=[123], policy="random-walk", out_dir=tmp_path / "rw", progress=False
    )
    assert 0.0 <= metrics["first_success_rate"] < 1.0
    cells = sum(
        metrics[k]
        for k in (
            "both_succeed_rate",
            "first_succeed_second_fail_rate",
            "first_fail_second_succeed_rate",
            "both_fail_rate",
        )
    )
    assert cells == pytest.approx(1.0)


def test_n_subtask_items_become_ordered_goal_sets(root):
    path = mp_task_file(root, "explicit_3", "train")
    items = json.loads(path.read_text())
    tasks = load_tasks(path)
    assert len(tasks) == len(items) > 0
    for item, task in zip(items, tasks):
        assert [list(g) for g in task.goal_sets] == item["goal_viewpoints_per_subtask"]
        assert task.budget_key == (item["start_region_name"], *item["end_region_name_per_subtask"])
        assert task.task_type == "explicit"
    noroom = load_tasks(path, "noroom")
    assert {t.task_type for t in noroom} == {"noroom_mp"}
    assert noroom[0].budget_key == (items[0]["start_region_name"], *items[0]["object_name_per_subtask"])


def test_task_files_vocabulary_and_config_checks(root, tmp_path):
    assert mp_task_file(root, "implicit", "val_seen") == root.path / "mp" / "implicit" / "asknav_val_seen.json"
    assert mp_task_file(root, "noroom", "test_seen") == root.path / "mp" / "noroom" / "noroom_test_seen.json"
    assert mp_task_file(root, "noroom", "train") == root.path / "mp" / "explicit" / "asknav_train.json"
    assert file_task_kind("x/noroom_test_seen.json", "asknav") == "noroom"
    assert file_task_kind("x/asknav_test_seen.json", "asknav") == "asknav"
    vocab = AgentData(root, mp_config(tmp_path, "explicit")).build_vocab()
    assert "first" in vocab.index and "then" in vocab.index
    for good in (None, "explicit", "implicit", "noroom", "explicit_3", "implicit_3", "noroom_4"):
        check_mp_tasks(good)
    for bad in ("implicit_1", "explicit_1", "mp", 3):
        with pytest.raises(DataError):
            check_mp_tasks(bad)


def test_ordered_completion_uses_the_metric_options_success_test():
    dists = [[3.0, 2.0, 2.0, 5.0], [4.0, 3.0, 2.5, 2.0]]  # reaches subtask 1 at step 1, ends exactly at radius
    assert ordered_completion(dists, MetricOptions(2.0)) == [1, 3]
    assert ordered_completion(dists, MetricOptions(2.0, "<")) == [-1, -1]
    assert ordered_completion(dists, MetricOptions(2.5, "<")) == [1, 3]


def test_ordered_completion_agrees_with_metrics_progress(root, tmp_path):
    _, episodes = teacher_run(root, tmp_path, "explicit")
    rng = np.random.default_rng(0)
    rows = []
    for row in episodes.to_dict("records"):  # shuffle the distances so some subtasks are missed or out of order
        dists = [list(rng.permutation(np.asarray(d))) for d in row["goal_dists"]]
        rows.append({**row, "goal_dists": dists, "subtask_completion": ordered_completion(dists, MetricOptions(2.0))})
    frame = pd.DataFrame(rows)
    scored = per_episode(frame)
    done = frame["subtask_completion"].apply(lambda c: sum(1 for s in c if s >= 0) if c[0] >= 0 else 0)
    # progress counts the completed prefix of the priority order
    prefix = frame["subtask_completion"].apply(lambda c: next((k for k, s in enumerate(c) if s < 0), len(c)))
    assert np.allclose(scored["progress"], prefix / frame["n_subtasks"])
    assert (done >= prefix).all()


def test_mp_agent_trains_with_first_goal_class_and_selects_on_task_success(root, tmp_path):
    from vnla_tools.agent.checkpoint import load_checkpoint
    from vnla_tools.agent.trainer import train

    config = mp_config(tmp_path, "explicit").replace(n_iters=2)
    run = tmp_path / "run"
    train(config, root, run, progress=False)
    state = load_checkpoint(run / "checkpoints" / "last.pt")
    assert state["model"]["nav_head.weight"].shape[0] == len(MP_NAV_CLASSES)
    log = pd.read_csv(run / "metrics.csv")
    assert {"val_seen_success", "val_unseen_success"} <= set(log.columns)
    assert log["val_seen_success"].between(0, 1).all()
    metrics, _ = evaluate(
        root, config, split="test_unseen", seeds=[123], run_dir=run, out_dir=tmp_path / "ev", progress=False
    )
    assert metrics["task_type"] == "explicit" and 0.0 <= metrics["first_success_rate"] <= 1.0


@pytest.mark.parametrize(
    "name, task_type", [("cpu_mp_explicit_seed", "explicit"), ("cpu_mp_implicit_seed", "implicit")]
)
def test_teacher_completes_every_task_under_the_seed_configs(root, tmp_path, name, task_type):
    sizes = {k: v for k, v in TINY_CONFIG.items() if k != "base"}
    config = load_config(name, sizes)
    assert (config.episode.first_goal, config.model.mp_ask_head, config.episode.mp_lookahead) == (
        "compat",
        "lstm",
        "compat",
    )
    assert config.model.ask_loss_on_probabilities is True and config.episode.max_episode_length == 60
    for ask in ("none", "teacher"):
        out = tmp_path / f"{name}_{ask}"
        metrics, _ = evaluate(
            root,
            config,
            split="test_seen",
            seeds=[123],
            policy="teacher",
            ask_policy=ask,
            out_dir=out,
            time_budget="max",
            progress=False,
        )
        assert metrics["task_type"] == task_type and metrics["num"] > 0
        if ask == "none":
            assert metrics["task_success_rate"] == metrics["first_success_rate"] == 1.0
        episodes = pd.read_parquet(out / "episodes.parquet")
        assert not episodes["actions"].apply(lambda a: FIRST_GOAL in list(a)).any()  # compat: no marker step


def test_mixed_training_split_draws_original_and_mp_episodes_at_the_ratio(root, tmp_path):
    from vnla_tools.agent.multipriority import mix_training_tasks

    config = mp_config(tmp_path, "explicit", mix_original=0.5, mix_total=20)
    data = AgentData(root, config)
    train = data.tasks("train")
    kinds = [t.task_type for t in train]
    assert len(train) == 20 and kinds.count("asknav") == 10 and kinds.count("explicit") == 10
    assert len({t.instr_id for t in train}) == 20
    assert [t.instr_id for t in AgentData(root, config).tasks("train")] == [t.instr_id for t in train]  # same seed
    assert all(t.task_type == "explicit" for t in data.tasks("val_seen"))  # validation is not mixed
    manifest = data.manifest(["train"])["task_files"]["train"]
    assert manifest["mixed_with"]["path"].endswith("asknav_train.json") and manifest["mixed_with"]["episodes"] == 20
    # mix_total 0: the largest set both can fill (0.75 of it original)
    mp, original = list(range(40)), [f"o{k}" for k in range(30)]
    mixed = mix_training_tasks(mp, original, 0.75, 0, seed=1)
    assert len(mixed) == 40 and sum(isinstance(x, str) for x in mixed) == 30
    with pytest.raises(DataError, match="needs 45 original"):
        mix_training_tasks(mp, original, 0.75, 60, seed=1)
    with pytest.raises(DataError, match="mix_original"):
        mp_config(tmp_path, "explicit", mix_original=1.0)
    with pytest.raises(DataError, match="multi-priority config"):
        load_config("cpu_default", {"mix_original": 0.5})


def test_n_subtask_implicit_items_become_any_order_tasks(root):
    from vnla_tools.agent.evaluator import config_for_tasks
    from vnla_tools.agent.multipriority import any_order

    path = mp_task_file(root, "implicit_3", "train")
    items = json.loads(path.read_text())
    tasks = load_tasks(path)
    assert len(tasks) == len(items) > 0
    for item, task in zip(items, tasks):
        assert task.task_type == "implicit" and any_order(task)
        assert [list(g) for g in task.goal_sets] == item["goal_viewpoints_per_subtask"]
        assert task.extra == {k: item[k] for k in ("short_path_length", "long_path_length")}
    assert not any(any_order(t) for t in load_tasks(mp_task_file(root, "implicit", "train")))
    assert config_for_tasks(path) == ("cpu_mp_implicit_3", "implicit (3 subtasks)")
