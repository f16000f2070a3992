"""Statistics of multi-priority datasets: Table 4.4.1's columns plus each filter's removals.

"Mean trajectory length" = mean over all trajectories of a split (one per goal combination) of
their number of entries, both stops included -- the definition the original rows use too
(docs/reference/datasets.md §1). Removal counts belong to a generation unit (the pooled seen unit of the implicit
generator feeds three splits, so its three rows repeat the same counts).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from vnla_tools.tasks.mp_common import REASONS, House, HouseOutcome

EXTRA_REASONS = ("start_region_without_goals",)
COLUMNS = (
    "type",
    "unit",
    "split",
    "data_points",
    "mean_trajectory_length",
    "trajectories",
    "houses",
    "source_items",
    "houses_without_tasks",
    "candidates",
    "valid",
) + tuple(f"removed_{r}" for r in REASONS + EXTRA_REASONS)


@dataclass
class SplitSummary:
    """What the statistics need of one written split."""

    data_points: int
    lengths: list[int]  # every trajectory's length
    scans: set[str]


@dataclass
class UnitStats:
    """Counts of one generation unit."""

    name: str
    folder: str
    houses: list[House]
    outcomes: list[HouseOutcome]
    valid: int


def _lengths(tasks: Sequence[dict]) -> tuple[int, float | None]:
    lengths = [len(t) for task in tasks for t in task["trajectories"]]
    return len(lengths), (sum(lengths) / len(lengths) if lengths else None)


def source_row(kind: str, split: str, items: Sequence[dict]) -> dict:
    """The original dataset's row (data points and mean trajectory length), for comparison."""
    count, mean = _lengths(items)
    return {
        "type": f"original {kind}",
        "split": split,
        "data_points": len(items),
        "mean_trajectory_length": mean,
        "trajectories": count,
        "houses": len({item["scan"] for item in items}),
        "source_items": len(items),
    }


def stats_rows(unit: UnitStats, per_split: Mapping[str, SplitSummary]) -> list[dict]:
    """One row per output split of a unit."""
    removed: dict[str, int] = {}
    for outcome in unit.outcomes:
        for reason, n in outcome.removed.items():
            removed[reason] = removed.get(reason, 0) + n
    common = {
        "type": unit.folder,
        "unit": unit.name,
        "source_items": sum(len(h.items) for h in unit.houses),
        "houses_without_tasks": sum(1 for o in unit.outcomes if not o.records),
        "candidates": sum(o.candidates for o in unit.outcomes),
        "valid": unit.valid,
    }
    common.update({f"removed_{r}": removed.get(r, 0) for r in REASONS + EXTRA_REASONS})
    rows = []
    for split, summary in per_split.items():
        lengths = summary.lengths
        rows.append(
            dict(
                common,
                split=split,
                data_points=summary.data_points,
                mean_trajectory_length=sum(lengths) / len(lengths) if lengths else None,
                trajectories=len(lengths),
                houses=len(summary.scans),
            )
        )
    return rows


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4f}"
    return str(value)


def stats_csv(rows: Sequence[dict]) -> str:
    """CSV text with the :data:`COLUMNS` header (missing cells empty, floats with 4 decimals)."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in COLUMNS])
    return out.getvalue()


def stats_table(rows: Sequence[dict]) -> str:
    """A compact text table: Table 4.4.1's columns, then the non-zero removal counts per unit."""
    lines = [f"{'type':<18} {'split':<12} {'data points':>12} {'mean traj len (actions)':>24}"]
    for row in rows:
        mean = row.get("mean_trajectory_length")
        lines.append(
            f"{row['type']:<18} {row['split']:<12} {row['data_points']:>12,} {'' if mean is None else f'{mean:.2f}':>24}"
        )
    seen = set()
    for row in rows:
        if "unit" not in row or row["unit"] in seen:
            continue
        seen.add(row["unit"])
        parts = [f"{c[len('removed_') :]}={row[c]:,}" for c in COLUMNS if c.startswith("removed_") and row.get(c)]
        lines.append(
            f"{row['unit']}: {row['candidates']:,} candidates, {row['valid']:,} valid; removed: "
            + (", ".join(parts) or "none")
        )
    return "\n".join(lines)
