"""Training curves (docs/reference/metrics.md §5): validation metrics against training progress, seen and unseen together.

Two sources: the toolkit trainer's ``metrics.csv`` (one row per validation, columns
``iteration`` and ``val_<split>_<metric>``) and the original VNLA ``intermediate_scores.txt``
(Python reprs of score dicts with no separator; even-numbered dicts are val_seen, odd val_unseen;
x = evaluation index 1, 2, ...).
"""

from __future__ import annotations

import ast
import csv
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from vnla_tools.errors import DataError
from vnla_tools.report.figures import SERIES_COLOURS, save_png

CURVE_SPLITS = ("val_seen", "val_unseen")
TRAIN_LOSS = "training_loss"  # panel of the train_* loss columns of metrics.csv
TRAIN_LOSS_SERIES = {"train_loss": "total", "train_nav_loss": "navigation", "train_ask_loss": "asking"}
PREFERRED_METRICS = (TRAIN_LOSS, "success", "success_rate", "oracle", "oracle_rate", "nav_error", "loss", "asks")
RATES = ("success", "success_rate", "oracle", "oracle_rate")  # fractions in the logs, shown in % as in the tables
AXIS_LABELS = {
    TRAIN_LOSS: "loss per step (training batches)",
    "success": "success rate (%)",
    "success_rate": "success rate (%)",
    "oracle": "oracle success rate (%)",
    "oracle_rate": "oracle success rate (%)",
    "nav_error": "navigation error (m)",
    "loss": "validation loss per step",
    "asks": "help requests per episode",
    "length": "path length (m)",
    "steps": "steps per episode",
}
PANEL_TITLES = {
    TRAIN_LOSS: "training loss",
    "success": "success rate",
    "oracle": "oracle success rate",
    "nav_error": "navigation error",
    "loss": "validation loss",
    "asks": "help requests",
}


def parse_intermediate_scores(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """``intermediate_scores.txt`` -> {"val_seen": [dict, ...], "val_unseen": [dict, ...]}."""
    path = Path(path)
    text = path.read_text(encoding="utf-8")
    dicts, depth, start, line = [], 0, None, 1
    for k, ch in enumerate(text):
        if ch == "\n":
            line += 1
        elif ch == "{":
            if depth == 0:
                start, start_line = k, line
            depth += 1
        elif ch == "}":
            depth -= 1
            if depth < 0:
                raise DataError("unbalanced '}'", path=path, line=line)
            if depth == 0:
                try:
                    value = ast.literal_eval(text[start : k + 1])
                except (ValueError, SyntaxError):
                    raise DataError("not a Python dict literal", path=path, line=start_line) from None
                if not isinstance(value, dict):
                    raise DataError("not a dict", path=path, line=start_line)
                dicts.append(value)
        elif depth == 0 and not ch.isspace():
            raise DataError(f"unexpected {ch!r} between score dicts", path=path, line=line)
    if depth:
        raise DataError("unterminated score dict", path=path, line=line)
    return {"val_seen": dicts[0::2], "val_unseen": dicts[1::2]}


def curves_from_metrics_csv(path: str | Path) -> tuple[str, dict[str, dict[str, list[float]]], list[float]]:
    """``metrics.csv`` -> (x label, {metric: {split: values}}, iterations)."""
    path = Path(path)
    with path.open(encoding="utf-8", newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows or "iteration" not in rows[0]:
        raise DataError("expected a header with an 'iteration' column and at least one row", path=path)
    x = [float(r["iteration"]) for r in rows]
    curves: dict[str, dict[str, list[float]]] = {}
    for column in rows[0]:
        if column in TRAIN_LOSS_SERIES:
            curves.setdefault(TRAIN_LOSS, {})[TRAIN_LOSS_SERIES[column]] = [_number(r[column]) for r in rows]
        for split in CURVE_SPLITS:
            prefix = split + "_"
            if column.startswith(prefix):
                curves.setdefault(column[len(prefix) :], {})[split] = [_number(r[column]) for r in rows]
    return "training iteration", curves, x


def curves_from_intermediate(path: str | Path) -> tuple[str, dict[str, dict[str, list[float]]], list[float]]:
    """``intermediate_scores.txt`` -> (x label, {metric: {split: values}}, evaluation indices)."""
    scores = parse_intermediate_scores(path)
    n = max(len(v) for v in scores.values()) if scores else 0
    curves: dict[str, dict[str, list[float]]] = {}
    for split, items in scores.items():
        for key in sorted({k for item in items for k, v in item.items() if isinstance(v, (int, float))}):
            values = [_number(item.get(key)) for item in items] + [math.nan] * (n - len(items))
            curves.setdefault(str(key), {})[split] = values
    return "evaluation index", curves, [float(i) for i in range(1, n + 1)]


def _number(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def plot_training_curves(
    curves: dict[str, dict[str, list[float]]], x: list[float], x_label: str, path: str | Path, title: str
) -> Path:
    """One panel per metric (training loss and the preferred ones first, at most 6), every series on it
    (the two validation splits; total, navigation and asking loss). Rates in %, distances in metres;
    the x axis starts at 0, so a run with a single validation still reads as a point on its run."""
    names = [m for m in PREFERRED_METRICS if m in curves] + sorted(m for m in curves if m not in PREFERRED_METRICS)
    names = names[:6]
    if not names:
        raise DataError("no validation metric to plot", field="metrics")
    cols = min(3, len(names))
    rows = math.ceil(len(names) / cols)
    fig = Figure(figsize=(4.6 * cols, 3.6 * rows), dpi=100)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    right = max(x) * 1.05 if x and max(x) > 0 else 1.0
    for ax, name in zip(axes, names):
        scale = 100.0 if name in RATES else 1.0
        for k, (series, values) in enumerate(curves[name].items()):
            shown = [v * scale for v in values]
            ax.plot(
                x,
                shown,
                marker="o",
                ms=5 if len(x) > 1 else 7,
                color=SERIES_COLOURS[k % len(SERIES_COLOURS)],
                label=series.replace("_", " "),
            )
        ax.set_title(PANEL_TITLES.get(name, name.replace("_", " ")), fontsize=10)
        ax.set_xlabel(x_label)
        ax.set_ylabel(AXIS_LABELS.get(name, name.replace("_", " ")))
        ax.set_xlim(0, right)
        ax.ticklabel_format(axis="y", useOffset=False)
        if name in RATES:
            ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes[len(names) :]:
        ax.set_visible(False)
    fig.suptitle(title if len(x) > 1 else f"{title}\n(a single validation, at {x_label} {x[0]:g})")
    fig.subplots_adjust(hspace=0.45, wspace=0.3)
    return save_png(fig, path)
