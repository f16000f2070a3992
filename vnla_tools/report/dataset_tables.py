"""Dataset-statistics tables (dissertation Tables 4.4.1 and 4.4.6) from the ``stats.csv`` files.

``vnla gen-tasks`` writes ``<root>/<kind>/<kind>_stats.csv`` (one row per split: ``split``,
``tasks``, ``mean_trajectory_length``, ...) and ``vnla gen-mp`` writes ``<root>/mp/<type>/stats.csv``
(``type``, ``split``, ``data_points``, ``mean_trajectory_length``, ...). Table 4.4.1 stacks the
original AskNav rows, the explicit and the implicit multi-priority rows; Table 4.4.6 holds the
NoRoom multi-priority rows. A block whose file is absent is left out; a table with no block is
not made.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from vnla_tools.errors import DataError
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.report.tables import Table, split_order, split_title

HEADER = ["Dataset", "Split", "Number of data points", "Average trajectory length (steps)"]
# (block label, file relative to the data root, column holding the number of data points)
TABLE_4_4_1 = (
    ("Original VNLA", Path("asknav") / "asknav_stats.csv", "tasks"),
    ("Explicit multi-priority", Path("mp") / "explicit" / "stats.csv", "data_points"),
    ("Implicit multi-priority", Path("mp") / "implicit" / "stats.csv", "data_points"),
)
TABLE_4_4_6 = (("NoRoom explicit multi-priority", Path("mp") / "noroom" / "stats.csv", "data_points"),)


def read_stats(path: Path, count_column: str) -> list[tuple[str, int, float | None]]:
    """(split, data points, mean trajectory length) per row of a stats CSV; empty splits are skipped."""
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
    except OSError as exc:
        raise DataError(f"cannot read statistics ({exc.strerror})", path=path) from None
    out = []
    for line, row in enumerate(rows, start=2):
        for column in ("split", count_column, "mean_trajectory_length"):
            if column not in row or row[column] is None:
                raise DataError(f"missing column '{column}'", path=path, line=line, field=column)
        try:
            count = int(row[count_column])
            mean = float(row["mean_trajectory_length"]) if row["mean_trajectory_length"] not in ("", "nan") else None
        except ValueError:
            raise DataError("not a number", path=path, line=line, field=count_column) from None
        if count > 0:
            out.append((row["split"], count, mean))
    return sorted(out, key=lambda r: split_order(r[0]))


def _table(name: str, title: str, root: DataRoot, blocks: tuple[tuple[str, Path, str], ...]) -> Table | None:
    sections: list[tuple[str | None, list[list[str]]]] = []
    records: list[dict] = []
    for label, relative, column in blocks:
        path = root.path / relative
        if not path.is_file():
            continue
        rows = []
        for split, count, mean in read_stats(path, column):
            shown = "–" if mean is None or not math.isfinite(mean) else f"{mean:.2f}"
            rows.append([label, split_title(split), f"{count:,}", shown])
            records.append(
                {
                    "dataset": label,
                    "split": split,
                    "data_points": count,
                    "mean_trajectory_length": mean,
                    "file": relative.as_posix(),
                }
            )
        if rows:
            sections.append((None, rows))
    if not sections:
        return None
    return Table(name, title, list(HEADER), sections, records)


def dataset_tables(root: DataRoot) -> list[Table]:
    """Tables 4.4.1 (``dataset_stats``) and 4.4.6 (``dataset_stats_noroom``) of a data root, where it has their files."""
    tables = [
        _table(
            "dataset_stats",
            "Statistics on the original and the explicit and implicit multi-priority datasets (Table 4.4.1).",
            root,
            TABLE_4_4_1,
        ),
        _table(
            "dataset_stats_noroom",
            "Statistics on the NoRoom datasets for explicit multi-priority tasks (Table 4.4.6).",
            root,
            TABLE_4_4_6,
        ),
    ]
    return [t for t in tables if t is not None]
