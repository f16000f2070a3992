"""Training curves from metrics.csv and VNLA's intermediate_scores.txt (docs/reference/metrics.md §5)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from vnla_tools.errors import DataError
from vnla_tools.report.curves import (
    curves_from_intermediate,
    curves_from_metrics_csv,
    parse_intermediate_scores,
    plot_training_curves,
)

SCORES = (
    "{'success_rate': 0.1, 'nav_error': 9.5}{'success_rate': 0.05, 'nav_error': 11.0}\n"
    "{'success_rate': 0.2, 'nav_error': 8.0, 'split': 'val_seen'}{'success_rate': 0.07, 'nav_error': 10.5}"
)


def test_intermediate_scores_alternate_seen_unseen(tmp_path: Path) -> None:
    path = tmp_path / "intermediate_scores.txt"
    path.write_text(SCORES)
    scores = parse_intermediate_scores(path)
    assert [d["success_rate"] for d in scores["val_seen"]] == [0.1, 0.2]
    assert [d["success_rate"] for d in scores["val_unseen"]] == [0.05, 0.07]
    label, curves, x = curves_from_intermediate(path)
    assert label == "evaluation index" and x == [1.0, 2.0]
    assert curves["nav_error"]["val_unseen"] == [11.0, 10.5]
    assert "split" not in curves  # non-numeric entries are not curves


@pytest.mark.parametrize(("text", "line"), [("{'a': 1}\nxx{'a': 2}", 2), ("{'a': 1}{'a': ", 1), ("{'a': }", 1)])
def test_bad_intermediate_scores(tmp_path: Path, text: str, line: int) -> None:
    path = tmp_path / "intermediate_scores.txt"
    path.write_text(text)
    with pytest.raises(DataError) as err:
        parse_intermediate_scores(path)
    assert err.value.line == line


def test_metrics_csv_curves_and_plot(tmp_path: Path) -> None:
    path = tmp_path / "metrics.csv"
    path.write_text(
        "iteration,train_loss,val_seen_success,val_unseen_success,val_seen_nav_error\n"
        "250,1.5,0.1,0.05,9.0\n500,1.2,0.2,,8.0\n"
    )
    label, curves, x = curves_from_metrics_csv(path)
    assert x == [250.0, 500.0] and set(curves) == {"training_loss", "success", "nav_error"}
    assert curves["success"]["val_seen"] == [0.1, 0.2] and math.isnan(curves["success"]["val_unseen"][1])
    assert curves["training_loss"] == {"total": [1.5, 1.2]}  # the training-loss panel
    png = plot_training_curves(curves, x, label, tmp_path / "curves.png", "Validation during training")
    assert png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(DataError):
        plot_training_curves({}, x, label, tmp_path / "none.png", "empty")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(DataError, match="iteration"):
        curves_from_metrics_csv(empty)


def test_curve_axes_carry_units_and_start_at_zero(tmp_path: Path, monkeypatch) -> None:
    """Rates in %, nav error in metres, a loss panel, and a single validation drawn on an axis from 0."""
    from matplotlib.figure import Figure

    seen = {}
    original = Figure.savefig

    def capture(self, *args, **kwargs):
        seen["axes"] = [
            (ax.get_title(), ax.get_ylabel(), ax.get_xlim(), [tuple(l.get_ydata()) for l in ax.lines])
            for ax in self.axes
            if ax.get_visible()
        ]
        seen["title"] = self._suptitle.get_text()
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", capture)
    path = tmp_path / "metrics.csv"
    path.write_text("iteration,train_loss,train_nav_loss,val_seen_success,val_seen_nav_error\n2,1.5,1.0,0.25,9.0\n")
    label, curves, x = curves_from_metrics_csv(path)
    plot_training_curves(curves, x, label, tmp_path / "one.png", "Validation during training")
    panels = {title: (ylabel, xlim, ys) for title, ylabel, xlim, ys in seen["axes"]}
    assert panels["training loss"][2] == [(1.5,), (1.0,)]
    assert panels["success rate"][0] == "success rate (%)" and panels["success rate"][2] == [(25.0,)]
    assert panels["navigation error"][0] == "navigation error (m)"
    assert all(xlim[0] == 0 and xlim[1] > 2 for _, xlim, _ in panels.values())
    assert "a single validation" in seen["title"]
