"""Episode maps: a top-down plot of a house's navigation graph with one episode drawn on it.

One panel per level (viewpoints clustered by height), viewpoints coloured by room type, the
agent's path (arrows), the teacher's reference path (dashed), the goals of every subtask, the start,
the stop and the steps where help was requested.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from vnla_tools.errors import DataError
from vnla_tools.io.connectivity import NavGraph
from vnla_tools.io.dataroot import DataRoot
from vnla_tools.io.labels import region_table
from vnla_tools.io.panorama_regions import panorama_to_region
from vnla_tools.report.figures import save_png

LEVEL_GAP = 0.5  # metres between sorted viewpoint heights that start a new level
LEVEL_MIN_SHARE = 0.1  # smaller height clusters (stairs) join the nearest level
GOAL_COLOURS = ("#e6ab02", "#e7298a", "#1b9e77", "#7570b3", "#66a61e")
ROOM_CMAP = (
    "#8dd3c7",
    "#ffffb3",
    "#bebada",
    "#fb8072",
    "#80b1d3",
    "#fdb462",
    "#b3de69",
    "#fccde5",
    "#d9d9d9",
    "#bc80bd",
    "#ccebc5",
    "#ffed6f",
    "#a6cee3",
    "#b2df8a",
    "#fb9a99",
    "#fdbf6f",
    "#cab2d6",
    "#ffff99",
    "#1f78b4",
    "#33a02c",
    "#e31a1c",
    "#ff7f00",
    "#6a3d9a",
    "#b15928",
    "#66c2a5",
    "#fc8d62",
    "#8da0cb",
    "#e78ac3",
    "#a6d854",
    "#ffd92f",
    "#e5c494",
)


def level_labels(heights: np.ndarray, gap: float = LEVEL_GAP, min_share: float = LEVEL_MIN_SHARE) -> np.ndarray:
    """Level index (0 = lowest) of each height: split sorted heights at gaps > ``gap``; clusters
    holding less than ``min_share`` of the viewpoints (or fewer than 3) join the nearest level."""
    z = np.asarray(heights, dtype=np.float64)
    if z.size == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.argsort(z, kind="stable")
    cluster = np.empty(len(z), dtype=np.int64)
    cluster[order] = np.concatenate([[0], np.cumsum(np.diff(z[order]) > gap)])
    sizes = np.bincount(cluster)
    big = np.flatnonzero(sizes >= max(3, min_share * len(z)))
    if big.size == 0:
        return np.zeros(len(z), dtype=np.int64)
    means = np.array([z[cluster == k].mean() for k in big])
    return np.argmin(np.abs(z[:, None] - means[None, :]), axis=1).astype(np.int64)


def room_names() -> dict[str, str]:
    """Region letter -> Matterport room-type name."""
    table = region_table()
    return dict(zip(table["letter"], table["matterport_name"]))


def viewpoint_rooms(root: DataRoot | None, scan: str, episodes: pd.DataFrame | None = None) -> dict[str, str]:
    """Room letter of each viewpoint: the data root's panorama->region mapping when it has one, else
    the letters the episode rows recorded for their trajectory points (``{}`` when neither)."""
    if root is not None:
        try:
            return panorama_to_region(root, scan)
        except DataError:
            pass
    rooms: dict[str, str] = {}
    if episodes is not None and len(episodes):
        for traj, letters in zip(episodes["trajectory"], episodes["rooms"]):
            for vp, letter in zip(traj, letters):
                if letter:
                    rooms.setdefault(str(vp), str(letter))
    return rooms


def sample_episodes(outcomes: Sequence[bool], per_outcome: int, seed: int = 0) -> list[int]:
    """Positions of up to ``per_outcome`` successes and as many failures, drawn with a seeded generator."""
    rng = np.random.default_rng(seed)
    flags = np.asarray(outcomes, dtype=bool)
    chosen: list[int] = []
    for wanted in (True, False):
        pool = np.flatnonzero(flags == wanted)
        if pool.size:
            take = rng.choice(pool, size=min(per_outcome, pool.size), replace=False)
            chosen.extend(int(i) for i in np.sort(take))
    return chosen


def _dedupe(points: Sequence[str]) -> list[str]:
    out: list[str] = []
    for p in points:
        if not out or out[-1] != p:
            out.append(p)
    return out


def plot_episode_map(
    graph: NavGraph,
    episode: Mapping[str, Any],
    rooms: Mapping[str, str],
    path: str | Path,
    title: str,
) -> Path:
    """Write a PNG map of one ``episodes.parquet`` row on ``graph`` (its scan's navigation graph)."""
    nodes = np.flatnonzero(graph.included)
    if nodes.size == 0:
        raise DataError(f"scan {graph.scan} has no included viewpoint", field="included")
    levels = np.full(graph.num_viewpoints, -1, dtype=np.int64)
    levels[nodes] = level_labels(graph.positions[nodes, 2])
    n_levels = int(levels.max()) + 1
    xy = graph.positions[:, :2]
    names = room_names()
    letters = sorted({rooms.get(graph.ids[i], "") for i in nodes} - {""})
    letter_colour = {letter: ROOM_CMAP[k % len(ROOM_CMAP)] for k, letter in enumerate(letters)}

    traj = [str(v) for v in episode["trajectory"]]
    agent = [graph.ix(v) for v in _dedupe(traj)]
    reference = [graph.ix(str(v)) for v in _dedupe(list(episode["reference_path"]))]
    goals = [[graph.ix(str(g)) for g in subtask] for subtask in episode["goal_viewpoints"]]
    asks = sorted({graph.ix(traj[int(i)]) for i in episode["ask_steps"]})

    fig = Figure(figsize=(6.2 * n_levels + 2.8, 6.4), dpi=100)
    axes = np.atleast_1d(fig.subplots(1, n_levels))
    for level, ax in enumerate(axes):
        here = nodes[levels[nodes] == level]
        on = set(here.tolist())
        edges = [(xy[a], xy[b]) for a, b in graph.edges if a in on and b in on]
        ax.add_collection(LineCollection(edges, colors="#b0b0b0", linewidths=0.8, zorder=1))
        crossing = graph.edges[levels[graph.edges[:, 0]] != levels[graph.edges[:, 1]]]
        stairs = sorted({int(i) for i in crossing.ravel() if i in on})
        if stairs:
            ax.scatter(
                xy[stairs, 0],
                xy[stairs, 1],
                marker="s",
                s=110,
                facecolors="none",
                edgecolors="black",
                linewidths=1.0,
                linestyle=":",
                zorder=2,
            )
        colours = [letter_colour.get(rooms.get(graph.ids[i], ""), "#eeeeee") for i in here]
        ax.scatter(xy[here, 0], xy[here, 1], s=34, c=colours, edgecolors="#555555", linewidths=0.5, zorder=2)

        ref = [(xy[a], xy[b]) for a, b in zip(reference, reference[1:]) if a in on and b in on]
        ax.add_collection(LineCollection(ref, colors="#2ca02c", linewidths=7, alpha=0.35, zorder=3, capstyle="round"))
        ax.add_collection(LineCollection(ref, colors="#1a7a1a", linewidths=1.4, linestyles="--", zorder=3))
        seg = np.array([(a, b) for a, b in zip(agent, agent[1:]) if a in on and b in on], dtype=np.int64)
        if seg.size:
            start, delta = xy[seg[:, 0]], xy[seg[:, 1]] - xy[seg[:, 0]]
            ax.quiver(
                start[:, 0],
                start[:, 1],
                delta[:, 0],
                delta[:, 1],
                angles="xy",
                scale_units="xy",
                scale=1,
                color="#1f4e9c",
                width=0.006,
                headwidth=4,
                headlength=5,
                zorder=4,
            )
        for k, subtask in enumerate(goals):
            g = [i for i in subtask if i in on]
            if g:
                ax.scatter(
                    xy[g, 0],
                    xy[g, 1],
                    marker="*",
                    s=330,
                    c=GOAL_COLOURS[k % len(GOAL_COLOURS)],
                    edgecolors="black",
                    linewidths=0.8,
                    zorder=5,
                )
        a = [i for i in asks if i in on]
        if a:
            ax.scatter(xy[a, 0], xy[a, 1], s=190, facecolors="none", edgecolors="#d62728", linewidths=2.0, zorder=6)
        if agent[0] in on:
            ax.scatter(*xy[agent[0]], marker="^", s=170, c="white", edgecolors="black", linewidths=1.6, zorder=7)
        if agent[-1] in on:
            ax.scatter(*xy[agent[-1]], marker="X", s=110, c="black", zorder=7)
        height = graph.positions[here, 2].mean() if here.size else float("nan")
        ax.set_title(f"level {level} (z ≈ {height:.1f} m, {here.size} viewpoints)", fontsize=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.autoscale_view()
        ax.margins(0.08)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(alpha=0.2)

    handles = [
        Line2D([], [], color="#1f4e9c", lw=2, marker=">", label="agent path"),
        Line2D([], [], color="#2ca02c", lw=6, alpha=0.45, label="teacher reference path"),
        Line2D([], [], ls="", marker="s", ms=10, mfc="none", mec="black", label="edge to another level"),
        Line2D([], [], ls="", marker="^", ms=10, mfc="white", mec="black", label="start"),
        Line2D([], [], ls="", marker="X", ms=10, color="black", label="agent stop"),
        Line2D(
            [],
            [],
            ls="",
            marker="o",
            ms=11,
            mfc="none",
            mec="#d62728",
            mew=2,
            label=f"help requested ({len(episode['ask_steps'])} steps)",
        ),
    ]
    for k in range(len(goals)):
        which = "goal" if len(goals) == 1 else f"goal of subtask {k + 1}"
        handles.append(
            Line2D(
                [], [], ls="", marker="*", ms=15, color=GOAL_COLOURS[k % len(GOAL_COLOURS)], mec="black", label=which
            )
        )
    first = fig.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.0, 0.93), fontsize=8, title="episode")
    room_handles = [
        Line2D(
            [], [], ls="", marker="o", ms=8, color=letter_colour[c], mec="#555555", label=f"{c}: {names.get(c, '?')}"
        )
        for c in letters
    ]
    if room_handles:
        fig.legend(
            handles=room_handles,
            loc="lower left",
            bbox_to_anchor=(1.0, 0.02),
            fontsize=7,
            title="room type",
            ncol=1 if len(room_handles) <= 14 else 2,
        )
    fig.add_artist(first)
    fig.suptitle(title, fontsize=11)
    fig.subplots_adjust(left=0.06, right=0.98, top=0.88, bottom=0.1, wspace=0.18)
    return save_png(fig, path)
