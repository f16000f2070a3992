"""Result tables laid out like the dissertation's, rendered as Markdown, LaTeX and CSV.

Original tasks (Tables 3.4.2-3.4.7): one row per model, metric columns, a Seen and an Unseen block.
Multi-priority tasks (Tables 4.4.4, 4.4.5, 4.4.7): metric rows, one column per split (Test Seen,
Test Unseen). Rates are printed in %, lengths in metres, two decimals; with several seeds a cell is
``mean ± std`` over seeds, or (``cells``) the mean alone or ``mean ± 1.95·SEM`` (VNLA's error
bars). The toolkit's extra measures (SPL, nDTW, SDTW, Progress, PPL) follow the
dissertation's columns/rows.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from vnla_tools.errors import DataError

# (metrics key, printed name, unit) — unit "%" values are fractions printed x100.
ORIGINAL_COLUMNS: dict[str, list[tuple[str, str, str]]] = {
    "asknav": [
        ("success_rate", "Success Rate", "%"),
        ("oracle_rate", "Oracle Success Rate", "%"),
        ("room_success_rate", "Room Success Rate", "%"),
        ("nav_error", "Navigation Error", "m"),
        ("length", "Length", "m"),
        ("steps", "Steps", ""),
        ("time_budget", "Time Budget", "steps"),
        ("spl", "SPL", "%"),
        ("ndtw", "nDTW", "%"),
        ("sdtw", "SDTW", "%"),
    ],
}
ORIGINAL_COLUMNS["noroom"] = [c for c in ORIGINAL_COLUMNS["asknav"] if c[0] != "room_success_rate"]

_EXTRA_ROWS = [
    ("spl", "SPL", "%"),
    ("ndtw", "nDTW", "%"),
    ("sdtw", "SDTW", "%"),
    ("progress", "Progress", "%"),
    ("ppl", "PPL", "%"),
]
MP_ROWS: dict[str, list[tuple[str, str, str]]] = {
    "explicit": [
        ("task_success_rate", "Task Success Rate", "%"),
        ("first_success_rate", "First Success Rate", "%"),
        ("second_success_rate", "Second Success Rate", "%"),
        ("first_succeed_second_fail_rate", "First-succeed-second-fail Rate", "%"),
        ("first_fail_second_succeed_rate", "First-fail-second-succeed Rate", "%"),
        ("both_fail_rate", "Both-fail Rate", "%"),
        ("first_room_success_rate", "First Room Success Rate", "%"),
        ("second_room_success_rate", "Second Room Success Rate", "%"),
        ("length", "Length", "m"),
        ("steps", "Steps", ""),
        ("time_budget", "Time Budget", "steps"),
        *_EXTRA_ROWS,
    ],
    "implicit": [
        ("task_success_rate", "Task Success Rate", "%"),
        ("first_success_rate", "First Success Rate", "%"),
        ("second_success_rate", "Second Success Rate", "%"),
        ("wrong_order_success_rate", "Wrong-order Success Rate", "%"),
        ("correct_order_actual_steps", "Successful Steps", ""),
        ("successful_step_savings", "Successful Step Savings", ""),
        ("steps", "Steps", ""),
        ("time_budget", "Time Budget", "steps"),
        *_EXTRA_ROWS,
    ],
}
MP_ROWS["noroom_mp"] = [r for r in MP_ROWS["explicit"] if "room" not in r[0]]

TASK_TITLES = {
    "asknav": 'tasks in the form of "find [object] in [room]" (AskNav)',
    "noroom": 'tasks in the form of "find [object]" (NoRoom)',
    "explicit": "explicit multi-priority tasks",
    "implicit": "implicit multi-priority tasks",
    "noroom_mp": "explicit multi-priority tasks on NoRoom datasets",
}


@dataclass
class Table:
    """A rendered-agnostic table: header, sections of rows (a section may have a label), CSV records."""

    name: str
    title: str
    header: list[str]
    sections: list[tuple[str | None, list[list[str]]]]
    records: list[dict[str, Any]] = field(default_factory=list)


def split_parts(split: str) -> tuple[str, str]:
    """``test_seen`` -> (``test``, ``seen``); a split without a seen/unseen suffix is its own phase."""
    for side in ("seen", "unseen"):
        if split.endswith("_" + side):
            return split[: -len(side) - 1], side
    return split, ""


def split_title(split: str) -> str:
    """``test_unseen`` -> ``Test Unseen``."""
    return " ".join(part.capitalize() for part in split.split("_"))


def _header(name: str, unit: str) -> str:
    return f"{name} ({unit})" if unit else name


def format_value(mean: float | None, std: float | None, unit: str, pm: str = "±") -> str:
    """Two-decimal cell (x100 for rates); ``mean ± std`` when std is known; an en dash for no value."""
    if mean is None or not math.isfinite(mean):
        return "–"
    scale = 100.0 if unit == "%" else 1.0
    text = f"{mean * scale:.2f}"
    if std is not None and math.isfinite(std):
        text += f" {pm} {std * scale:.2f}"
    return text


CELLS = ("std", "mean", "sem")  # mean ± std, the mean alone, mean ± 1.95·SEM
CELL_WORDS = {"std": "mean ± std over seeds", "mean": "the mean over seeds", "sem": "mean ± 1.95·SEM over seeds"}


def check_cells(cells: str) -> None:
    """``cells`` must be one of :data:`CELLS`."""
    if cells not in CELLS:
        raise DataError(f"cells '{cells}' is not one of {', '.join(CELLS)}", field="cells")


def _cell(
    summary: Mapping[str, Any], key: str, unit: str, cells: str = "std"
) -> tuple[str, float | None, float | None]:
    """(printed cell, mean, std); the printed spread follows ``cells``."""
    mean = summary.get("mean", {}).get(key)
    std = summary.get("std", {}).get(key)
    spread = {"std": std, "mean": None, "sem": summary.get("sem195", {}).get(key)}[cells]
    return format_value(mean, spread, unit), mean, std


def original_table(
    name: str,
    task_type: str,
    phase: str,
    models: Sequence[tuple[str, Mapping[str, Mapping[str, Any]]]],
    cells: str = "std",
) -> Table:
    """Tables 3.4.2-3.4.7: ``models`` = [(row label, {split: summarize_seeds output})], blocks by split."""
    check_cells(cells)
    columns = ORIGINAL_COLUMNS[task_type]
    splits = sorted({s for _, by_split in models for s in by_split}, key=split_order)
    sections: list[tuple[str | None, list[list[str]]]] = []
    records: list[dict[str, Any]] = []
    for split in splits:
        rows = []
        for label, by_split in models:
            if split not in by_split:
                continue
            row = [label]
            record: dict[str, Any] = {"split": split, "model": label, "seeds": len(by_split[split].get("seeds", []))}
            for key, _, unit in columns:
                text, mean, std = _cell(by_split[split], key, unit, cells)
                row.append(text)
                record[key] = mean
                record[f"{key}_std"] = std
                record[f"{key}_sem195"] = by_split[split].get("sem195", {}).get(key)
            rows.append(row)
            records.append(record)
        _, side = split_parts(split)
        sections.append((side.capitalize() if side else split_title(split), rows))
    header = ["Model"] + [_header(n, u) for _, n, u in columns]
    title = f"Results ({split_title(phase)}) for {TASK_TITLES[task_type]}, one row per model."
    return Table(name, title, header, sections, records)


def mp_table(
    name: str, label: str, task_type: str, by_split: Mapping[str, Mapping[str, Any]], cells: str = "std"
) -> Table:
    """Tables 4.4.4/4.4.5/4.4.7: metric rows, one column per split."""
    check_cells(cells)
    rows_spec = MP_ROWS[task_type]
    splits = sorted(by_split, key=split_order)
    rows, records = [], []
    for key, printed, unit in rows_spec:
        row = [_header(printed, unit)]
        for split in splits:
            text, mean, std = _cell(by_split[split], key, unit, cells)
            row.append(text)
            records.append(
                {
                    "metric": key,
                    "split": split,
                    "mean": mean,
                    "std": std,
                    "sem195": by_split[split].get("sem195", {}).get(key),
                    "seeds": len(by_split[split].get("seeds", [])),
                }
            )
        rows.append(row)
    header = ["Metric"] + [split_title(s) for s in splits]
    title = f"Results for {label} performing {TASK_TITLES[task_type]}."
    return Table(name, title, header, [(None, rows)], records)


def split_order(split: str) -> tuple[int, str, int]:
    """Sort key: train, val, test phases; seen before unseen."""
    phase, side = split_parts(split)
    phase_rank = {"train": 0, "val": 1, "test": 2}.get(phase, 3)
    return phase_rank, phase, {"seen": 0, "unseen": 1}.get(side, 2)


def to_markdown(table: Table) -> str:
    """GitHub-flavoured Markdown; a section label is a bold full row, like the dissertation's "Seen"."""
    width = len(table.header)
    lines = [f"**{table.title}**", "", "| " + " | ".join(table.header) + " |", "|" + "---|" * width]
    for label, rows in table.sections:
        if label is not None:
            lines.append("| " + " | ".join([f"**{label}**"] + [""] * (width - 1)) + " |")
        lines.extend("| " + " | ".join(row) + " |" for row in rows)
    return "\n".join(lines) + "\n"


_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


def latex_escape(text: str) -> str:
    """Escape LaTeX's special characters; ± and – become math/ASCII forms."""
    escaped = "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)
    return escaped.replace("±", r"$\pm$").replace("–", "--")


def to_latex(table: Table) -> str:
    """A ``table`` environment with a booktabs ``tabular``; section labels span the full width."""
    width = len(table.header)
    lines = [
        r"\begin{table}[htbp]",
        r"\centering",
        r"\begin{tabular}{l" + "r" * (width - 1) + "}",
        r"\toprule",
        " & ".join(latex_escape(h) for h in table.header) + r" \\",
        r"\midrule",
    ]
    for k, (label, rows) in enumerate(table.sections):
        if label is not None:
            if k:
                lines.append(r"\midrule")
            lines.append(rf"\multicolumn{{{width}}}{{c}}{{{latex_escape(label)}}} \\")
            lines.append(r"\midrule")
        lines.extend(" & ".join(latex_escape(c) for c in row) + r" \\" for row in rows)
    lines += [
        r"\bottomrule",
        r"\end{tabular}",
        rf"\caption{{{latex_escape(table.title)}}}",
        rf"\label{{tab:{table.name}}}",
        r"\end{table}",
    ]
    return "\n".join(lines) + "\n"


def to_csv(table: Table) -> str:
    """The table's records (unscaled means and stds over seeds) as CSV, columns in first-seen order."""
    columns: list[str] = []
    for record in table.records:
        columns.extend(k for k in record if k not in columns)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for record in table.records:
        writer.writerow({k: _csv_value(record.get(k)) for k in columns})
    return buffer.getvalue()


def _csv_value(value: Any) -> Any:
    if isinstance(value, float):
        return "" if not math.isfinite(value) else repr(value)
    return "" if value is None else value
