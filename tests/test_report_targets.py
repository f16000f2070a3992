"""The demo's learning-target table: each check reads the right evaluations and judges them."""

from __future__ import annotations

import json
from pathlib import Path

from vnla_tools.report.targets import Result, demo_targets, targets_met, within_noise


def _metrics(runs: Path, run: str, folder: str, num: int = 100, **mean: float) -> None:
    path = runs / run / "eval" / folder / "metrics.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"mean": {"num": num, **mean}}), encoding="utf-8")


def _write_demo(runs: Path, unseen_learned: float = 0.20, implicit_savings: float = 1.5) -> None:
    for split, learned in (("test_seen", 0.30), ("test_unseen", unseen_learned)):
        _metrics(runs, "baseline", f"{split}_model_learned", success_rate=learned, steps=15.0, time_budget=20.0)
        _metrics(runs, "baseline", f"{split}_no_ask", success_rate=0.05, steps=20.0, time_budget=20.0)
        _metrics(runs, "random-walk", split, success_rate=0.04, steps=20.0, time_budget=20.0)
        _metrics(runs, "random-walk", f"noroom_mp_{split}", task_success_rate=0.0)
        _metrics(runs, "com", f"{split}_model_learned", success_rate=learned - 0.02, steps=16.0, time_budget=20.0)
        _metrics(runs, "explicit", f"{split}_model_learned", task_success_rate=0.12, steps=50.0, time_budget=58.0)
        _metrics(runs, "explicit", f"noroom_mp_{split}", task_success_rate=0.03)
        _metrics(
            runs,
            "implicit",
            f"{split}_model_learned",
            task_success_rate=0.11,
            successful_step_savings=implicit_savings,
            steps=40.0,
            time_budget=45.0,
        )


def _verdicts(runs: Path) -> dict[str, str]:
    table = demo_targets(runs)
    return {row[0]: row[-1] for _, rows in table.sections for row in rows}


def test_every_target_met_on_a_demo_that_learned(tmp_path: Path) -> None:
    _write_demo(tmp_path)
    table = demo_targets(tmp_path)
    assert targets_met(table) == (12, 12)
    rows = {row[0]: row for _, section in table.sections for row in section}
    assert rows["AskNav success: learned asking / random walk"][2] == "7.50× (30.00 % vs 4.00 %)"
    assert rows["Baseline success: unseen / seen houses"][3] == "20.00 % = 0.67× seen"


def test_each_failure_is_named_on_its_split(tmp_path: Path) -> None:
    _write_demo(tmp_path, unseen_learned=0.29, implicit_savings=-0.5)
    verdicts = _verdicts(tmp_path)
    assert verdicts["Baseline success: unseen / seen houses"] == "no"  # 0.97, outside 0.5-0.85
    assert verdicts["Implicit successful step savings (steps)"] == "no"
    _metrics(tmp_path, "explicit", "test_unseen_model_learned", task_success_rate=0.05, steps=50.0, time_budget=58.0)
    _metrics(tmp_path, "baseline", "test_unseen_model_learned", success_rate=0.2, steps=20.0, time_budget=20.0)
    verdicts = _verdicts(tmp_path)
    assert verdicts["Explicit multi-priority task success"] == "seen only"
    assert verdicts["Mean Steps of baseline (of its Time Budget)"] == "seen only"


def test_a_missing_evaluation_leaves_its_target_unmet(tmp_path: Path) -> None:
    _write_demo(tmp_path)
    (tmp_path / "random-walk" / "eval" / "noroom_mp_test_seen" / "metrics.json").unlink()
    table = demo_targets(tmp_path)
    row = next(r for _, rows in table.sections for r in rows if r[0].startswith("NoRoom-MP"))
    assert row[2] == "–" and row[-1] == "unseen only"
    assert targets_met(table) == (11, 12)


def test_within_noise_uses_the_binomial_error_of_the_difference() -> None:
    base = Result({"success_rate": 0.5}, 100)
    # noise 1.95 * sqrt(a(1-a)/100 + b(1-b)/100) = 0.1355 at a = 0.37, 0.1352 at a = 0.36
    assert within_noise(Result({"success_rate": 0.37}, 100), base) is not None
    assert within_noise(Result({"success_rate": 0.37}, 100), base)[1]  # type: ignore[index]
    assert not within_noise(Result({"success_rate": 0.36}, 100), base)[1]  # type: ignore[index]
