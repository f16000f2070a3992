"""`vnla report` end to end on synthetic runs over a tiny two-level house (tables, figures, maps, index)."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from test_report_support import rooms_of, write_data_root, write_run

from cli import vnla
from vnla_tools.errors import DataError
from vnla_tools.metrics import summarize_seeds
from vnla_tools.report.build import build_report
from vnla_tools.report.discover import discover_runs, run_episodes


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    base = tmp_path_factory.mktemp("report")
    data = base / "data"
    graph = write_data_root(data)
    rooms = rooms_of(graph, data)
    (data / "com").mkdir()
    labels = [f"item {k}" for k in range(12)]
    torch.save(torch.rand(12, 12, generator=torch.Generator().manual_seed(0)), data / "com" / "tiny.pt")
    (data / "com" / "tiny.labels.txt").write_text("".join(f"{x}\n" for x in labels))
    runs = base / "runs"
    write_run(runs, "baseline", graph, rooms, "asknav", data, n=8, skill=0.6)
    write_run(
        runs,
        "with_com",
        graph,
        rooms,
        "asknav",
        data,
        n=8,
        skill=0.7,
        config_extra={"com": {"path": "com/tiny"}, "label": "With COM"},
        com_file=data / "com" / "tiny.pt",
    )
    write_run(
        runs,
        "with_ro",
        graph,
        rooms,
        "asknav",
        data,
        n=3,
        seeds=(1,),
        config_extra={"com": "ro"},
        com_file=data / "com" / "ro_pmi.pt",
    )
    (runs / "with_com" / "metrics.csv").write_text(
        "iteration,val_seen_success,val_unseen_success\n10,0.1,0.05\n20,0.2,0.1\n"
    )
    write_run(runs, "explicit", graph, rooms, "explicit", data, n=8)
    write_run(runs, "implicit", graph, rooms, "implicit", data, n=8)
    out = base / "reports"
    result = build_report([runs], out, maps_per_outcome=1)
    return base, runs, out, result


def test_report_writes_every_part(built) -> None:
    _, _, out, result = built
    assert result.runs == ["baseline", "explicit", "implicit", "with_com", "with_ro"]
    assert result.tables == ["asknav_test", "mp_explicit_test", "mp_implicit_test"]
    for name in result.tables:
        for suffix in (".md", ".tex", ".csv"):
            assert (out / "tables" / f"{name}{suffix}").is_file()
    for run in result.runs[:4]:
        assert (out / "figures" / f"{run}_test_help.png").is_file()
        assert (out / "figures" / f"{run}_test_reasons.png").is_file()
        assert (out / "metrics" / run / "test_seen.json").is_file()
        assert len(list((out / "maps" / run).glob("*.png"))) == 2  # one success, one failure
    assert (out / "figures" / "with_com_com.png").is_file()
    assert (out / "figures" / "with_com_training.png").is_file()
    assert not (out / "figures" / "baseline_training.png").exists()
    assert not (out / "figures" / "baseline_com.png").exists()
    assert not (out / "figures" / "with_ro_com.png").exists()  # its manifest's matrix was never built
    assert any("with_ro" in n and "COM" in n for n in result.notes)
    for png in out.rglob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    manifest = json.loads((out / "report.json").read_text())
    assert list(manifest["files"]) == sorted(manifest["files"]) and "index.md" in manifest["files"]
    assert not list(out.rglob("*.tmp"))


def test_index_links_resolve(built) -> None:
    _, _, out, _ = built
    text = (out / "index.md").read_text()
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert len(links) >= 3 * 3 + 4 * 2 + 1 + 4 * 2
    for link in links:
        assert (out / link).is_file(), link
    assert "With COM" in text and "d <= 2 m" in text


def test_original_table_layout_and_values(built) -> None:
    _, runs, out, _ = built
    md = (out / "tables" / "asknav_test.md").read_text().splitlines()
    header = md[2]
    assert header.startswith("| Model | Success Rate (%) | Oracle Success Rate (%) | Room Success Rate (%) |")
    blocks = [i for i, line in enumerate(md) if line.startswith("| **")]
    assert [md[i].split("|")[1].strip() for i in blocks] == ["**Seen**", "**Unseen**"]
    assert [line.split("|")[1].strip() for line in md[blocks[0] + 1 : blocks[1]]] == ["baseline", "With COM", "with_ro"]
    episodes = run_episodes(discover_runs([runs / "baseline"])[0])
    expected = summarize_seeds(episodes[episodes["split"] == "test_unseen"])
    rows = list(csv.DictReader((out / "tables" / "asknav_test.csv").open()))
    row = next(r for r in rows if r["model"] == "baseline" and r["split"] == "test_unseen")
    assert float(row["success_rate"]) == pytest.approx(expected["mean"]["success_rate"])
    assert float(row["nav_error_std"]) == pytest.approx(expected["std"]["nav_error"])
    cell = f"{100 * expected['mean']['success_rate']:.2f} ± {100 * expected['std']['success_rate']:.2f}"
    assert cell in md[blocks[1] + 1]
    tex = (out / "tables" / "asknav_test.tex").read_text()
    assert r"\multicolumn{11}{c}{Seen}" in tex and r"Success Rate (\%)" in tex and r"$\pm$" in tex


def test_mp_tables_have_metric_rows_and_split_columns(built) -> None:
    _, _, out, _ = built
    explicit = (out / "tables" / "mp_explicit_test.md").read_text().splitlines()
    assert explicit[2] == "| Metric | Test Seen | Test Unseen |"
    names = [line.split("|")[1].strip() for line in explicit[4:]]
    assert names[:10] == [
        "Task Success Rate (%)",
        "First Success Rate (%)",
        "Second Success Rate (%)",
        "First-succeed-second-fail Rate (%)",
        "First-fail-second-succeed Rate (%)",
        "Both-fail Rate (%)",
        "First Room Success Rate (%)",
        "Second Room Success Rate (%)",
        "Length (m)",
        "Steps",
    ]
    implicit = (out / "tables" / "mp_implicit_test.md").read_text()
    assert "| Wrong-order Success Rate (%) |" in implicit and "| Successful Step Savings |" in implicit


def test_recorded_metrics_keep_radius_and_comparison(built) -> None:
    _, _, out, _ = built
    saved = json.loads((out / "metrics" / "explicit" / "test_unseen.json").read_text())
    assert saved["radius"] == 2.0 and saved["comparison"] == "<=" and saved["seeds"] == [1, 2]
    assert set(saved["per_seed"]) == {"1", "2"} and "both_succeed_rate" in saved["mean"]


def test_rebuild_is_deterministic_and_drops_stale_files(built, tmp_path) -> None:
    _, runs, out, _ = built
    again = tmp_path / "again"
    build_report([runs / "explicit"], again, maps_per_outcome=1)
    mine = [p.relative_to(again) for p in again.rglob("*") if p.is_file() and "explicit" in p.as_posix()]
    assert len(mine) >= 2 + 2 + 2 + 3  # figures, maps, metrics, tables of the run
    for rel in mine:
        assert (again / rel).read_bytes() == (out / rel).read_bytes(), rel
    build_report([runs / "explicit"], again, maps_per_outcome=0)
    assert not list((again / "maps").rglob("*.png"))
    assert (again / "tables" / "mp_explicit_test.md").is_file()


def test_discovery_is_tolerant(tmp_path) -> None:
    base = tmp_path
    data = base / "data"
    graph = write_data_root(data)
    rooms = rooms_of(graph, data)
    runs = base / "runs"
    plain = write_run(runs, "plain", graph, rooms, "asknav", data, seeds=(1,), n=3)
    (plain / "config.json").unlink()  # eval/<split>/ without config: the folder above eval/
    deep = write_run(runs, "group/deep", graph, rooms, "noroom", data, seeds=(1,), n=3)
    (deep / "eval").rename(deep / "evaluations")  # config.json found upwards
    found = discover_runs([runs])
    assert [r.name for r in found] == ["group/deep", "plain"]
    assert [len(r.episode_files) for r in found] == [2, 2]
    assert found[0].slug == "group_deep" and found[0].config["task_kind"] == "noroom"
    with pytest.raises(DataError, match="does not exist"):
        discover_runs([base / "missing"])


def test_bad_episode_file_is_a_data_error(tmp_path) -> None:
    folder = tmp_path / "runs" / "broken" / "eval" / "test_seen"
    folder.mkdir(parents=True)
    (folder / "episodes.parquet").write_bytes(b"not parquet")
    with pytest.raises(DataError, match="episodes.parquet"):
        build_report([tmp_path / "runs"], tmp_path / "out")
    assert not (tmp_path / "out" / "index.md").exists()


def test_cli_report(built, tmp_path) -> None:
    _, runs, _, _ = built
    result = CliRunner().invoke(
        vnla,
        [
            "report",
            "--runs",
            str(runs / "implicit"),
            "--out",
            str(tmp_path / "r"),
            "--maps",
            "0",
            "--radius",
            "3.0",
            "--comparison",
            "<",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "1 run(s), 1 table(s)" in result.output
    saved = json.loads((tmp_path / "r" / "metrics" / "implicit" / "test_seen.json").read_text())
    assert saved["radius"] == 3.0 and saved["comparison"] == "<"
    bad = CliRunner().invoke(vnla, ["report", "--runs", str(tmp_path / "none")])
    assert isinstance(bad.exception, DataError)


def test_mixed_runs_folder_sorted_and_unique(tmp_path) -> None:
    data = tmp_path / "data"
    graph = write_data_root(data)
    rooms = rooms_of(graph, data)
    a = write_run(tmp_path / "a", "same", graph, rooms, "asknav", data, seeds=(1,), n=2)
    b = write_run(tmp_path / "b", "same", graph, rooms, "asknav", data, seeds=(1,), n=2)
    found = discover_runs([tmp_path / "a", tmp_path / "b"])
    assert [r.name for r in found] == ["same", "same-2"] and {r.path for r in found} == {a, b}
    assert np.all([len(r.episode_files) == 2 for r in found])


def test_policies_of_one_run_become_separate_rows(tmp_path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    from test_report_support import random_rows

    from vnla_tools.episodes import EPISODE_SCHEMA

    data = tmp_path / "data"
    graph = write_data_root(data)
    rooms = rooms_of(graph, data)
    run = write_run(tmp_path / "runs", "base", graph, rooms, "asknav", data, seeds=(1,), n=4)
    (run / "manifest.json").write_text(json.dumps({"data": {"data_root": str(data)}}))
    (run / "config.json").write_text(json.dumps({"task_kind": "asknav"}))  # data root only in the manifest
    for split in ("test_seen", "test_unseen"):
        rows = random_rows(graph, rooms, "asknav", split, 1, 4, 1.0)
        for row in rows:
            row["policy"] = "teacher"
        folder = run / "eval" / f"{split}_teacher_none"
        folder.mkdir()
        pq.write_table(pa.Table.from_pylist(rows, schema=EPISODE_SCHEMA), folder / "episodes.parquet")
    result = build_report([tmp_path / "runs"], tmp_path / "out", maps_per_outcome=1)
    assert result.runs == ["base [model]", "base [teacher]"]
    md = (tmp_path / "out" / "tables" / "asknav_test.md").read_text()
    assert "| base (model) |" in md and "| base (teacher) |" in md
    assert len(list((tmp_path / "out" / "maps" / "base_teacher").glob("*.png"))) >= 1  # graphs via manifest.json


def test_run_evaluated_on_two_task_families_gives_two_tables(tmp_path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    from test_report_support import random_rows

    from vnla_tools.episodes import EPISODE_SCHEMA

    data = tmp_path / "data"
    graph = write_data_root(data)
    rooms = rooms_of(graph, data)
    run = write_run(tmp_path / "runs", "mp", graph, rooms, "explicit", data, seeds=(1,), n=4)
    rows = random_rows(graph, rooms, "noroom_mp", "test_seen", 1, 4, 0.9)
    rows += random_rows(graph, rooms, "asknav", "test_seen", 1, 2, 0.9)  # transformed originals in an MP file
    folder = run / "eval" / "noroom_test_seen"
    folder.mkdir()
    pq.write_table(pa.Table.from_pylist(rows, schema=EPISODE_SCHEMA), folder / "episodes.parquet")
    result = build_report([tmp_path / "runs"], tmp_path / "out", maps_per_outcome=0)
    assert result.runs == ["mp [explicit]", "mp [noroom_mp]"]
    assert result.tables == ["mp_mp_explicit_test", "mp_mp_noroom_mp_test"]
    saved = json.loads((tmp_path / "out" / "metrics" / "mp_noroom_mp" / "test_seen.json").read_text())
    assert saved["task_type"] == "noroom_mp" and saved["mean"]["original_num"] == 2
    md = (tmp_path / "out" / "tables" / "mp_mp_noroom_mp_test.md").read_text()
    assert "Room Success" not in md and "| Metric | Test Seen |" in md


def test_cells_option_prints_mean_or_sem(built, tmp_path) -> None:
    _, runs, _, _ = built
    episodes = run_episodes(discover_runs([runs / "baseline"])[0])
    expected = summarize_seeds(episodes[episodes["split"] == "test_seen"])
    mean = f"{100 * expected['mean']['success_rate']:.2f}"
    for cells, text in (("sem", f"{mean} ± {100 * expected['sem195']['success_rate']:.2f}"), ("mean", mean)):
        out = tmp_path / cells
        build_report([runs / "baseline"], out, maps_per_outcome=0, cells=cells)
        row = next(
            line
            for line in (out / "tables" / "asknav_test.md").read_text().splitlines()
            if line.startswith("| baseline")
        )
        assert row.split("|")[2].strip() == text
        words = {"sem": "reads mean ± 1.95·SEM over seeds", "mean": "reads the mean over seeds"}[cells]
        assert words in (out / "index.md").read_text()
    with pytest.raises(DataError, match="cells"):
        build_report([runs / "baseline"], tmp_path / "bad", cells="median")


def test_dataset_statistics_tables_from_stats_files(tmp_path) -> None:
    root = tmp_path / "root"
    (root / "asknav").mkdir(parents=True)
    (root / "asknav" / "asknav_stats.csv").write_text(
        "split,houses,tasks,requested,trajectories,mean_goals,mean_trajectory_length\n"
        "train,3,120,120,130,1.0800,15.6000\nval_seen,3,0,0,0,,\ntest_seen,3,12,12,12,1.0000,14.2500\n"
    )
    (root / "mp" / "explicit").mkdir(parents=True)
    (root / "mp" / "explicit" / "stats.csv").write_text(
        "type,unit,split,data_points,mean_trajectory_length,trajectories\n"
        "explicit,seen,test_seen,40,33.1000,44\nexplicit,train,train,400,32.7400,420\n"
    )
    (root / "mp" / "noroom").mkdir(parents=True)
    (root / "mp" / "noroom" / "stats.csv").write_text(
        "type,unit,split,data_points,mean_trajectory_length\nnoroom,seen,test_seen,30,34.4600\n"
    )
    out = tmp_path / "report"
    result = build_report(None, out, dataset_stats=root)
    assert result.tables == ["dataset_stats", "dataset_stats_noroom"] and result.runs == []
    md = (out / "tables" / "dataset_stats.md").read_text()
    assert "| Original VNLA | Train | 120 | 15.60 |" in md and "| Original VNLA | Test Seen | 12 | 14.25 |" in md
    assert "Val Seen" not in md  # an empty split is left out
    lines = md.splitlines()
    assert lines.index("| Explicit multi-priority | Train | 400 | 32.74 |") < lines.index(
        "| Explicit multi-priority | Test Seen | 40 | 33.10 |"
    )
    assert "Implicit" not in md  # no implicit stats.csv: no block
    assert (
        "| NoRoom explicit multi-priority | Test Seen | 30 | 34.46 |"
        in (out / "tables" / "dataset_stats_noroom.md").read_text()
    )
    (root / "mp" / "noroom" / "stats.csv").write_text(
        "type,split,data_points,mean_trajectory_length\nnoroom,test_seen,many,3\n"
    )
    with pytest.raises(DataError, match=r"stats.csv:2.*data_points"):
        build_report(None, tmp_path / "bad", dataset_stats=root)
    with pytest.raises(DataError, match="no gen-tasks"):
        build_report(None, tmp_path / "none", dataset_stats=tmp_path / "empty")
