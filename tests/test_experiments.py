"""Every experiment of the dissertation as a named configuration: each table's configs train and
evaluate (a few iterations on a tiny world); docs/experiments.md covers every table; reproduce stages."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from agent_world import TINY_CONFIG, make_tiny_root

from vnla_tools.agent.config import config_names, load_config
from vnla_tools.agent.evaluator import evaluate
from vnla_tools.agent.trainer import train
from vnla_tools.com import build_com_files
from vnla_tools.errors import DataError
from vnla_tools.reproduce import experiments, reproduce_stages, run_reproduce
from vnla_tools.tasks.multipriority import MpOptions, generate_mp
from vnla_tools.tasks.original import generate_original_tasks, parse_sizes

DOCS = Path(__file__).resolve().parents[1] / "docs" / "experiments.md"
# configs of the experiments outside the tables (seed agents, mixed training, query ratio 1.0, COM variants)
FURTHER = (
    "cpu_mp_explicit_seed",
    "cpu_mp_implicit_seed",
    "cpu_mp_explicit_mix05",
    "cpu_mp_explicit_mix075",
    "cpu_mp_explicit_q1",
    "cpu_mp_implicit_q1",
    "cpu_com_row",
    "cpu_com_ws_raw",
    "cpu_com_all",
)
TINY = {k: v for k, v in TINY_CONFIG.items() if k != "base"}
TINY.update(n_iters=2, batch_size=4, log_every=2, save_every=2, val_max_tasks=2)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = make_tiny_root(tmp_path_factory.mktemp("experiments") / "root")
    sizes = parse_sizes("train=24,val_seen=6,val_unseen=8,test_seen=6,test_unseen=8")
    generate_original_tasks(root, seed=1, kinds=["noroom"], tasks_per_house=sizes, workers=1, progress=False)
    for variant, norm, options in (
        ("com", "pmi", {}),
        ("ro", "pmi", {}),
        ("ws", "pmi", {}),
        ("com", "row", {}),
        ("ws", "pmi", {"ws_normalisation": "none"}),
    ):
        build_com_files(root, variant=variant, norm=norm, **options)
    build_com_files(root, variant="com", split="all")
    for mp_type in ("explicit", "implicit", "noroom"):
        generate_mp(root, MpOptions(task_type=mp_type, cap=40, eval_size=12), progress=False)
    return root


def table_runs() -> list[tuple[str, str, str | None]]:
    """(config, table ids, eval task pattern) for every quick config of a table row, then the further ones."""
    seen: dict[tuple[str, str | None], list[str]] = {}
    for exp in experiments().values():
        for row in exp.rows:
            if row.quick_config:
                seen.setdefault((row.quick_config, row.eval_tasks), []).append(exp.id)
    runs = [(name, ",".join(ids), tasks) for (name, tasks), ids in seen.items()]
    return runs + [(name, "further", None) for name in FURTHER]


def test_every_table_row_names_shipped_configs_and_the_docs_cover_every_table():
    names = set(config_names())
    text = DOCS.read_text(encoding="utf-8")
    for exp in experiments().values():
        label = f"Fig. {exp.id[3:]}" if exp.id.startswith("fig") else exp.id
        assert re.search(rf"\|\s*{re.escape(label)}\b", text), f"docs/experiments.md has no row for {exp.id}"
        for row in exp.rows:
            if exp.unavailable:
                assert row.config is None and row.dissertation
                continue
            assert {row.config, row.quick_config} <= names, (exp.id, row.label)
            full, quick = load_config(row.config).to_dict(), load_config(row.quick_config).to_dict()
            for key in ("task_kind", "mp_tasks", "com", "max_episode_length", "nav_classes"):
                same = (full[key] == quick[key]) if key != "com" else ((full[key] is None) == (quick[key] is None))
                assert same, (exp.id, row.label, key)  # the CPU preset runs the same experiment
            if exp.layout in ("original", "mp"):
                assert all(len(v) == len(exp.columns) for v in row.dissertation.values())
    for name in FURTHER:
        assert name in names and name[4:] in names


@pytest.mark.parametrize("name, tables, eval_tasks", table_runs())
def test_config_trains_and_evaluates(root, tmp_path, name, tables, eval_tasks):
    config = load_config(name, TINY)
    if config.mp.tasks == "implicit":  # the tiny world's one unseen validation house yields no implicit task
        config = load_config(name, dict(TINY, val_splits=["val_seen"]))
    run = tmp_path / name
    summary = train(config, root, run, progress=False)
    assert summary.iterations == 2 and (run / "checkpoints" / "last.pt").is_file()
    tasks = root.path / eval_tasks.format(split="test_seen") if eval_tasks else None
    metrics, _ = evaluate(
        root,
        config,
        split="test_seen",
        seeds=[123],
        run_dir=run,
        tasks_file=tasks,
        out_dir=tmp_path / "eval",
        progress=False,
    )
    assert metrics["num"] > 0
    key = "success_rate" if metrics["task_type"] in ("asknav", "noroom") else "task_success_rate"
    assert 0.0 <= metrics[key] <= 1.0


def test_reproduce_stages_and_errors(root, tmp_path):
    stages, _ = reproduce_stages("4.4.7", tmp_path / "r", quick=True, data=root.path)
    names = [n for n, _ in stages]
    assert not any(n.startswith(("make-world", "gen-tasks", "gen-mp")) for n in names)  # the data root has them
    assert names[0].startswith("train Multi-priority VNLA (cpu_mp_explicit")
    assert [n for n in names if n.startswith("evaluate")] == [
        f"evaluate Multi-priority VNLA on noroom_{s} (2 seeds)" for s in ("test_seen", "test_unseen")
    ]
    fresh, _ = reproduce_stages("3.4.6", tmp_path / "fresh", quick=True)
    assert [n.split(" (")[0] for n, _ in fresh[:4]] == [
        "make-world",
        "gen-tasks",
        "build-com ro pmi",
        "build-com ws pmi",
    ]
    with pytest.raises(DataError, match="Han's question-answer agent"):
        reproduce_stages("3.4.3", tmp_path / "han")
    with pytest.raises(DataError, match="unknown table '9.9.9'"):
        reproduce_stages("9.9.9", tmp_path / "x")


def test_reproduce_dataset_table_beside_the_dissertation(root, tmp_path):
    result = run_reproduce("4.4.6", tmp_path / "r", quick=True, data=root.path, echo=lambda line: None)
    text = result.table_file.read_text()
    assert "| NoRoom explicit multi-priority | Test Seen |" in text and "/ 5,000 |" in text and "/ 34.46 |" in text
    assert (tmp_path / "r" / "reports" / "tables" / "dataset_stats_noroom.md").is_file()
    figure = run_reproduce("fig3.3.1", tmp_path / "f", quick=True, data=root.path, echo=lambda line: None)
    assert (tmp_path / "f" / "figure_3.3.1.png").read_bytes() == (root.path / "com" / "com_pmi.png").read_bytes()
    assert "figure_3.3.1.png" in figure.table_file.read_text()
