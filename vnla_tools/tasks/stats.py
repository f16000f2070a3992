"""Dataset statistics like the dissertation's Table 4.4.1: data points and mean trajectory length per split.

"Mean trajectory length" is the mean over **all** trajectories (one per goal) of the number of
teacher actions including the final stop (docs/reference/datasets.md §1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from vnla_tools.io.dataroot import TASK_SPLITS

COLUMNS = ("split", "houses", "tasks", "requested", "trajectories", "mean_goals", "mean_trajectory_length")
_HEADERS = ("Split", "Houses", "Data points", "Requested", "Trajectories", "Goals per task", "Mean trajectory length")


def split_statistics(
    per_split: Mapping[str, Sequence[dict]],
    houses: Mapping[str, int],
    requested: Mapping[str, int] | None = None,
) -> pd.DataFrame:
    """One row per split in ``TASK_SPLITS`` order (columns :data:`COLUMNS`)."""
    rows = []
    for split in TASK_SPLITS:
        items = per_split.get(split, [])
        lengths = np.array([len(t) for item in items for t in item["trajectories"]], dtype=np.float64)
        goals = np.array([len(item["trajectories"]) for item in items], dtype=np.float64)
        rows.append(
            {
                "split": split,
                "houses": int(houses.get(split, 0)),
                "tasks": len(items),
                "requested": int((requested or {}).get(split, len(items))),
                "trajectories": int(len(lengths)),
                "mean_goals": float(goals.mean()) if len(goals) else float("nan"),
                "mean_trajectory_length": float(lengths.mean()) if len(lengths) else float("nan"),
            }
        )
    return pd.DataFrame(rows, columns=list(COLUMNS))


def _cells(row: pd.Series, digits: int) -> list[str]:
    out = []
    for column in COLUMNS:
        value = row[column]
        if isinstance(value, float):
            out.append("" if np.isnan(value) else f"{value:.{digits}f}")
        else:
            out.append(str(value))
    return out


def statistics_csv(frame: pd.DataFrame) -> str:
    """CSV text (header = column names, 4 decimals)."""
    lines = [",".join(COLUMNS)] + [",".join(_cells(row, 4)) for _, row in frame.iterrows()]
    return "\n".join(lines) + "\n"


def statistics_markdown(frame: pd.DataFrame, title: str) -> str:
    """A Markdown table (2 decimals) under a ``title`` line."""
    lines = [f"{title}", "", "| " + " | ".join(_HEADERS) + " |", "|" + "---|" * len(_HEADERS)]
    lines += ["| " + " | ".join(_cells(row, 2)) + " |" for _, row in frame.iterrows()]
    return "\n".join(lines) + "\n"
