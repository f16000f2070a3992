"""The default demo's learning targets, checked against its evaluations: a table for the report.

Each target compares ``metrics.json`` files that ``vnla demo`` writes under ``runs/``; the
definitions (and why these thresholds) are in ``docs/agent.md`` "What the demo must show".
A missing evaluation leaves its cell empty and the target unmet.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from vnla_tools.report.tables import Table, split_title

SPLITS = ("test_seen", "test_unseen")
# (run name, evaluation folder under runs/<name>/eval/, with {split} filled in)
LEARNED = ("baseline", "{split}_model_learned")
ASKS_OFF = ("baseline", "{split}_no_ask")
RANDOM = ("random-walk", "{split}")
COM = ("com", "{split}_model_learned")
EXPLICIT = ("explicit", "{split}_model_learned")
IMPLICIT = ("implicit", "{split}_model_learned")
NOROOM_MP = ("explicit", "noroom_mp_{split}")
RANDOM_NOROOM_MP = ("random-walk", "noroom_mp_{split}")
STOPPING = (("baseline", LEARNED), ("COM", COM), ("explicit", EXPLICIT), ("implicit", IMPLICIT))
UNSEEN_OVER_SEEN = (0.5, 0.85)  # VNLA on real data: 34.23 / 51.45 = 0.67
NOISE_Z = 1.95  # VNLA's error-bar width, in standard errors


@dataclass(frozen=True)
class Result:
    """One evaluation's mean metrics and its number of tasks."""

    mean: dict[str, float | None]
    tasks: int

    def get(self, key: str) -> float | None:
        """The mean of ``key``; None where the evaluation has no finite value for it."""
        value = self.mean.get(key)
        return value if isinstance(value, (int, float)) and math.isfinite(value) else None


Lookup = Callable[[tuple[str, str], str], Result | None]
Cell = tuple[str, bool]  # (printed value, target met on this split)


def _reader(runs: Path) -> Lookup:
    def find(where: tuple[str, str], split: str) -> Result | None:
        path = runs / where[0] / "eval" / where[1].format(split=split) / "metrics.json"
        if not path.is_file():
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
        return Result(data["mean"], int(data["mean"].get("num") or data.get("num") or 0))

    return find


def _pct(value: float) -> str:
    return f"{100 * value:.2f} %"


def _values(first: Result | None, second: Result | None, key: str, second_key: str = "") -> tuple[float, float] | None:
    """(``first``'s ``key``, ``second``'s ``second_key`` or ``key``), or None where either is missing."""
    a = None if first is None else first.get(key)
    b = None if second is None else second.get(second_key or key)
    return None if a is None or b is None else (a, b)


def _ratio(top: Result | None, bottom: Result | None, key: str, at_least: float) -> Cell | None:
    pair = _values(top, bottom, key)
    if pair is None:
        return None
    a, b = pair
    ratio = a / b if b > 0 else math.inf if a > 0 else 0.0
    shown = "∞" if math.isinf(ratio) else f"{ratio:.2f}×"
    return f"{shown} ({_pct(a)} vs {_pct(b)})", ratio >= at_least


def _at_least(result: Result | None, key: str, threshold: float, strict: bool = False) -> Cell | None:
    value = None if result is None else result.get(key)
    if value is None:
        return None
    shown = _pct(value) if key.endswith("rate") else f"{value:.2f}"
    return shown, value > threshold if strict else value >= threshold


def _above(result: Result | None, reference: Result | None, key: str) -> Cell | None:
    pair = _values(result, reference, key)
    if pair is None:
        return None
    a, b = pair
    return f"{_pct(a)} vs {_pct(b)}", a > b


def within_noise(result: Result | None, reference: Result | None, key: str = "success_rate") -> Cell | None:
    """``result`` is no worse than ``reference`` beyond 1.95 binomial standard errors of their difference."""
    pair = _values(result, reference, key)
    if result is None or reference is None or pair is None:
        return None
    a, b = pair
    noise = NOISE_Z * math.sqrt(a * (1 - a) / max(result.tasks, 1) + b * (1 - b) / max(reference.tasks, 1))
    return f"{100 * (a - b):+.2f} points (noise ±{100 * noise:.2f})", a - b >= -noise


def _stops(result: Result | None) -> Cell | None:
    pair = _values(result, result, "steps", "time_budget")
    if pair is None:
        return None
    steps, budget = pair
    return f"{steps:.2f} of {budget:.2f}", steps < budget


def _row(target: str, criterion: str, cells: Sequence[Cell | None]) -> list[str]:
    shown = ["–" if c is None else c[0] for c in cells]
    met = [c is not None and c[1] for c in cells]
    verdict = (
        "yes"
        if all(met)
        else "no"
        if not any(met)
        else " and ".join(split_title(s).split()[-1].lower() for s, m in zip(SPLITS, met) if m) + " only"
    )
    return [target, criterion, *shown, verdict]


def demo_targets(runs: str | Path) -> Table:
    """The table of the demo's targets over the evaluations under ``runs`` (test seen and unseen)."""
    find = _reader(Path(runs))

    def per_split(check: Callable[[str], Cell | None]) -> list[Cell | None]:
        return [check(split) for split in SPLITS]

    rows = [
        _row(
            "AskNav success: learned asking / random walk",
            "≥ 3×",
            per_split(lambda s: _ratio(find(LEARNED, s), find(RANDOM, s), "success_rate", 3.0)),
        ),
        _row(
            "AskNav success: learned asking / the same model, asks off",
            "≥ 2×",
            per_split(lambda s: _ratio(find(LEARNED, s), find(ASKS_OFF, s), "success_rate", 2.0)),
        ),
        _row(
            "Explicit multi-priority task success",
            "≥ 10 %",
            per_split(lambda s: _at_least(find(EXPLICIT, s), "task_success_rate", 0.10)),
        ),
        _row(
            "Implicit multi-priority task success",
            "≥ 10 %",
            per_split(lambda s: _at_least(find(IMPLICIT, s), "task_success_rate", 0.10)),
        ),
        _row(
            "Implicit successful step savings (steps)",
            "> 0",
            per_split(lambda s: _at_least(find(IMPLICIT, s), "successful_step_savings", 0.0, strict=True)),
        ),
        _row(
            "NoRoom-MP task success: explicit agent vs random walk",
            "above",
            per_split(lambda s: _above(find(NOROOM_MP, s), find(RANDOM_NOROOM_MP, s), "task_success_rate")),
        ),
        _row(
            "AskNav success: COM agent − baseline",
            "within noise or better",
            per_split(lambda s: within_noise(find(COM, s), find(LEARNED, s))),
        ),
    ]
    rows += [
        _row(f"Mean Steps of {name} (of its Time Budget)", "below", [_stops(find(where, s)) for s in SPLITS])
        for name, where in STOPPING
    ]
    seen, unseen = (find(LEARNED, s) for s in SPLITS)
    low, high = UNSEEN_OVER_SEEN
    ratio: list[Cell | None] = [None, None]
    pair = _values(unseen, seen, "success_rate")
    if pair is not None and pair[1] > 0:
        value = pair[0] / pair[1]
        met = low <= value <= high
        ratio = [(_pct(pair[1]), met), (f"{_pct(pair[0])} = {value:.2f}× seen", met)]
    rows.append(_row("Baseline success: unseen / seen houses", f"{low}–{high} (VNLA: 0.67)", ratio))
    header = ["Target", "Criterion", *(split_title(s) for s in SPLITS), "Met"]
    records = [dict(zip(header, row)) for row in rows]
    title = "What the demo must show: each learning target, measured on the test splits (mean over seeds)."
    return Table("demo_targets", title, header, [(None, rows)], records)


def targets_met(table: Table) -> tuple[int, int]:
    """(targets met on both splits, targets) of a :func:`demo_targets` table."""
    rows = [row for _, section in table.sections for row in section]
    return sum(row[-1] == "yes" for row in rows), len(rows)
