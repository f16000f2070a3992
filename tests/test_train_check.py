"""`vnla check-train` on the captured training iteration of the original code (``train_capture/``)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from cli import vnla
from vnla_tools.agent.train_check import check_train


@pytest.fixture(scope="module")
def capture(original_reference: Path) -> Path:
    path = original_reference / "train_capture" / "train_capture.json.gz"
    if not path.exists():
        pytest.skip("no captured training iteration in the reference")
    return path


def test_the_captured_iteration_replays_exactly(capture: Path, original_run: Path, original_root) -> None:
    report = check_train(capture, original_run, original_root)
    assert report.ok, report.lines()[:5]
    assert (report.steps, report.rows) == (25, 20)
    assert report.compared["oracles"] > 7000 and report.compared["loss"] > 1000 and report.compared["model"] > 7000
    assert report.worst["loss"] <= 1e-5 and report.worst["model"] <= 1e-4
    assert report.lines()[-1].startswith("check-train: 25 steps, 20 rows, ") and report.lines()[-1].endswith("OK")


def test_a_broken_oracle_fails_and_names_the_first_difference(
    capture: Path, original_run: Path, original_root, tmp_path: Path
) -> None:
    """The asking teacher's uncertainty threshold moved (the capture's asks at step 0 are 'uncertain')."""
    run = tmp_path / "run"
    shutil.copytree(original_run, run)
    config = json.loads((run / "config.json").read_text())
    config["uncertain_threshold"] = 0.9
    (run / "config.json").write_text(json.dumps(config))
    result = CliRunner().invoke(
        vnla, ["check-train", str(capture), "--run", str(run), "--data", str(original_root.path)]
    )
    assert result.exit_code == 1
    first = result.output.splitlines()[0]
    assert first == "oracles: step 0, row 9: teacher_ask: toolkit 0, original 1"
    assert "first: oracles: step 0, row 9: teacher_ask" in result.output.splitlines()[-1]


def test_a_run_that_reencodes_only_changed_rows_is_refused(
    capture: Path, original_run: Path, original_root, tmp_path: Path
) -> None:
    from vnla_tools.errors import DataError

    run = tmp_path / "run"
    shutil.copytree(original_run, run)
    config = json.loads((run / "config.json").read_text())
    config["reencode"] = "changed"
    (run / "config.json").write_text(json.dumps(config))
    with pytest.raises(DataError, match="reencode"):
        check_train(capture, run, original_root)
