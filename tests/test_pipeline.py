"""The demo's plan (stages and order) and its refusal to overwrite a data root; the run itself is timed by hand."""

from __future__ import annotations

from pathlib import Path

import pytest

from vnla_tools.errors import DataError
from vnla_tools.pipeline import _batches, demo_stages, run_demo


def test_stages_cover_the_pipeline_in_order(tmp_path: Path) -> None:
    names = [stage.name for stage in demo_stages(tmp_path, quick=True)]
    assert names[0].startswith("make-world") and names[1].startswith("gen-tasks") and names[-1] == "report"
    assert [n.split()[1] for n in names if n.startswith("build-com")] == ["com", "ro", "ws"]
    assert [n.split()[1] for n in names if n.startswith("gen-mp")] == ["explicit", "implicit", "noroom"]
    trained = [n.split()[1] for n in names if n.startswith("train")]
    assert trained == ["baseline", "com", "explicit", "implicit"]
    first_eval = next(i for i, n in enumerate(names) if n.startswith("evaluate"))
    assert first_eval > names.index(next(n for n in names if n.startswith("train baseline")))
    assert sum("NoRoom MP" in n for n in names) == 4  # the explicit agent and the random walk
    assert sum(n.endswith("asks off") for n in names) == 2
    assert not (tmp_path / "data").exists()  # planning does no work


def test_trainings_run_side_by_side_and_travel_to_worker_processes(tmp_path: Path) -> None:
    import pickle

    stages = demo_stages(tmp_path, quick=False)
    together = [[s.name.split()[1] for s in batch] for batch in _batches(stages) if len(batch) > 1]
    assert together == [["com", "explicit", "implicit"]]  # the baseline trains first, alone
    for stage in stages:
        if stage.side_by_side:
            pickle.dumps(stage.work)  # spawned workers receive the call by pickle
    for name in ("com", "explicit", "implicit"):
        warm = next(s for s in stages if s.name.startswith(f"train {name}"))
        assert warm.work.args[0].training.init_from == str((tmp_path / "runs" / "baseline").resolve())
    baseline = next(s for s in stages if s.name.startswith("train baseline"))
    assert baseline.work.args[0].training.init_from is None


def test_demo_refuses_an_existing_data_root(tmp_path: Path) -> None:
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "something").write_text("x")
    with pytest.raises(DataError, match="already holds a data root"):
        run_demo(tmp_path, quick=True, echo=lambda line: None)


def test_quick_demo_runs_every_stage_end_to_end(tmp_path: Path) -> None:
    """`vnla demo --quick` (the README's main job) from nothing to a report with every table and figure."""
    from click.testing import CliRunner

    from cli import vnla

    result = CliRunner().invoke(vnla, ["demo", "--quick", "--out", str(tmp_path / "demo")], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    assert "learning targets met:" in result.output
    reports = tmp_path / "demo" / "reports"
    index = (reports / "index.md").read_text()
    assert index.index("### demo_targets") < index.index("### asknav_test")
    for table in (
        "demo_targets",
        "asknav_test",
        "mp_explicit_explicit_test",
        "mp_explicit_noroom_mp_test",
        "mp_implicit_test",
    ):
        for ext in ("md", "tex", "csv"):
            assert (reports / "tables" / f"{table}.{ext}").is_file(), (table, ext)
        assert f"tables/{table}.md" in index
    pngs = sorted(p.name for p in (reports / "figures").rglob("*.png"))
    assert any("help" in name for name in pngs) and any("reason" in name for name in pngs)
    assert list((reports / "maps").rglob("*.png")), "episode maps"
    for run in ("baseline", "com", "explicit", "implicit"):
        assert (tmp_path / "demo" / "runs" / run / "checkpoints" / "last.pt").is_file()
