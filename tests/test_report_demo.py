"""The demo's plan (stages and order) and its refusal to overwrite a data root; the run itself is timed by hand."""

from __future__ import annotations

from pathlib import Path

import pytest

from vnla_tools.errors import DataError
from vnla_tools.report.demo import demo_stages, run_demo


def test_stages_cover_the_pipeline_in_order(tmp_path: Path) -> None:
    names = [name for name, _ in demo_stages(tmp_path, quick=True)]
    assert names[0].startswith("make-world") and names[1].startswith("gen-tasks") and names[-1] == "report"
    assert [n.split()[1] for n in names if n.startswith("build-com")] == ["com", "ro", "ws"]
    assert [n.split()[1] for n in names if n.startswith("gen-mp")] == ["explicit", "implicit", "noroom"]
    trained = [n.split()[1] for n in names if n.startswith("train")]
    assert trained == ["baseline", "com", "explicit", "implicit"]
    first_eval = next(i for i, n in enumerate(names) if n.startswith("evaluate"))
    assert first_eval > names.index(next(n for n in names if n.startswith("train baseline")))
    assert sum("NoRoom MP" in n for n in names) == 2
    assert not (tmp_path / "data").exists()  # planning does no work


def test_demo_refuses_an_existing_data_root(tmp_path: Path) -> None:
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "something").write_text("x")
    with pytest.raises(DataError, match="already holds a data root"):
        run_demo(tmp_path, quick=True, echo=lambda line: None)
