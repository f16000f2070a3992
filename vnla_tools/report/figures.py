"""Help-request figures (dissertation Figs. 4.4.1-4.4.3): share of requests over normalised time.

Bars are grouped per bin (a, a+0.1], labelled 0.1 .. 1.0, one colour per series (e.g. Test Seen,
Test Unseen), each series summing to 100 %. The reason figure splits each series' requests by the
asking teacher's reason (stacked). Figures are written atomically as PNG without a timestamp, so the
same data gives the same bytes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from vnla_tools.io.atomic import atomic_output
from vnla_tools.metrics import HISTOGRAM_LABELS

SERIES_COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728")
REASON_COLOURS = {
    "deviated": "#d62728",
    "confused": "#9467bd",
    "unmoved": "#8c564b",
    "budget": "#1f77b4",
    "at goal, not stopping": "#2ca02c",
    "no teacher reason": "#7f7f7f",
    "other": "#bcbd22",
}


def save_png(fig: Figure, path: str | Path) -> Path:
    """Atomically write ``fig`` as a PNG with no time-dependent metadata."""
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", dpi=fig.dpi, bbox_inches="tight", metadata={"Software": None})
    return Path(path)


def plot_help_histogram(series: Mapping[str, Mapping[str, Any]], path: str | Path, title: str) -> Path:
    """Grouped bars of :func:`vnla_tools.metrics.help_histogram` outputs, one series per split."""
    fig = Figure(figsize=(8, 4.5), dpi=110)
    ax = fig.subplots()
    x = np.arange(len(HISTOGRAM_LABELS))
    names = list(series)
    width = 0.8 / max(1, len(names))
    top = 0.0
    for k, name in enumerate(names):
        hist = series[name]
        values = np.nan_to_num(np.asarray(hist["percent"], dtype=np.float64))
        top = max(top, float(values.max()) if values.size else 0.0)
        mean_asks = hist["mean_asks_per_episode"]
        asks = "n/a" if not math.isfinite(mean_asks) else f"{mean_asks:.2f}"
        label = f"{name} ({hist['n_asks']} requests, {asks} per episode)"
        ax.bar(
            x + (k - (len(names) - 1) / 2) * width,
            values,
            width,
            label=label,
            color=SERIES_COLOURS[k % len(SERIES_COLOURS)],
            edgecolor="black",
            linewidth=0.4,
        )
    ax.set_xticks(x)
    ax.set_xticklabels(HISTOGRAM_LABELS)
    ax.set_xlabel("Normalised time (bin (t - 0.1, t] labelled t; t = step / trajectory length)")
    ax.set_ylabel("Help requests (% of the series' requests)")
    ax.set_ylim(0, max(10.0, top * 1.15))
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=min(2, max(1, len(names))), fontsize=8)
    return save_png(fig, path)


def plot_reason_breakdown(series: Mapping[str, Mapping[str, Any]], path: str | Path, title: str) -> Path:
    """One panel per series: requests per time bin stacked by asking reason, in % of the series' requests."""
    names = list(series)
    fig = Figure(figsize=(6.5 * max(1, len(names)), 4.8), dpi=110)
    axes = np.atleast_1d(fig.subplots(1, max(1, len(names)), sharey=True))
    x = np.arange(len(HISTOGRAM_LABELS))
    top = 10.0
    for ax, name in zip(axes, names):
        breakdown = series[name]
        total = breakdown["n_recorded"]
        bottom = np.zeros(len(x))
        for group in breakdown["groups"]:
            counts = np.asarray(breakdown["by_bin"][group], dtype=np.float64)
            share = 100.0 * counts / total if total else counts
            pct = breakdown["percent"][group]
            label = f"{group} ({0.0 if not math.isfinite(pct) else pct:.1f}%)"
            ax.bar(
                x,
                share,
                0.75,
                bottom=bottom,
                label=label,
                color=REASON_COLOURS.get(group, "#17becf"),
                edgecolor="black",
                linewidth=0.3,
            )
            bottom += share
        top = max(top, float(bottom.max()) * 1.15)
        ax.set_xticks(x)
        ax.set_xticklabels(HISTOGRAM_LABELS)
        ax.set_xlabel("Normalised time")
        ax.set_title(f"{name}: {total} requests with a recorded reason", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
        ax.legend(
            loc="upper center",
            bbox_to_anchor=(0.5, -0.14),
            ncol=3,
            fontsize=8,
            title="asking reason (share of the series' requests)",
            title_fontsize=8,
        )
    axes[0].set_ylabel("Help requests (% of the series' requests)")
    axes[0].set_ylim(0, top)
    fig.suptitle(title)
    return save_png(fig, path)
