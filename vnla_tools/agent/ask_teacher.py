"""The asking teacher (docs/reference/oracles.md §3): the training target of the ask head, vectorised over a batch."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vnla_tools.nav.actions import ASK, ASK_IGNORE, DONT_ASK

REASONS = ("exceed", "arrive", "deviate", "uncertain", "unmoved", "why_not", "pass")
RULE_SETS = {
    "all": ("exceed", "arrive", "deviate", "uncertain", "unmoved", "why_not"),
    "rule_a_e": ("exceed", "arrive", "deviate"),
    "rule_b_d": ("exceed", "uncertain", "unmoved", "why_not"),
}


@dataclass(frozen=True)
class AskThresholds:
    """δ (metres), ε (nats) and μ (steps) of rules a, b, c."""

    deviate: float = 8.0
    uncertain: float = 1.0
    unmoved: int = 9


def entropy_gap(nav_dist: np.ndarray) -> np.ndarray:
    """ln(K) − H(p) per row, natural log over all K entries (0·ln 0 = 0)."""
    p = np.asarray(nav_dist, dtype=np.float64)
    return np.log(p.shape[1]) + (p * np.log(np.maximum(p, 1e-300))).sum(axis=1)


def ask_teacher(
    queries_unused: np.ndarray,
    at_goal: np.ndarray,
    nav_dist: np.ndarray,
    forward_class: int,
    deviation: np.ndarray,
    unmoved_run: np.ndarray,
    traj_len: np.ndarray,
    time_step: int,
    ended: np.ndarray,
    thresholds: AskThresholds = AskThresholds(),
    rules: str = "all",
) -> tuple[np.ndarray, np.ndarray]:
    """Ask targets ``[B]`` (dont_ask / ask / ``<ignore>``) and reason indices into :data:`REASONS`.

    ``at_goal``: the viewpoint is the nearest current goal; ``deviation``: distance from the
    viewpoint to the shortest path episode start -> goal nearest to it; ``unmoved_run``: how many
    trailing recorded viewpoints (start pose included) are identical. First matching rule wins.
    """
    n = len(queries_unused)
    active = set(RULE_SETS[rules])
    tests = {
        "exceed": (np.asarray(queries_unused) <= 0, DONT_ASK),
        "arrive": (np.asarray(at_goal, bool) & (np.argmax(nav_dist, axis=1) == forward_class), ASK),
        "deviate": (np.asarray(deviation) > thresholds.deviate, ASK),
        "uncertain": (entropy_gap(nav_dist) < thresholds.uncertain - 1e-9, ASK),
        "unmoved": (np.asarray(unmoved_run) >= thresholds.unmoved, ASK),
        "why_not": (np.asarray(queries_unused) >= np.asarray(traj_len) - time_step, ASK),
    }
    target = np.full(n, DONT_ASK, dtype=np.int64)
    reason = np.full(n, REASONS.index("pass"), dtype=np.int64)
    decided = np.zeros(n, dtype=bool)
    for name in RULE_SETS["all"]:
        if name not in active:
            continue
        hit, value = tests[name]
        fire = hit & ~decided
        target[fire] = value
        reason[fire] = REASONS.index(name)
        decided |= fire
    ended = np.asarray(ended, bool)
    target[ended] = ASK_IGNORE  # an ended episode keeps the rules' reason, as the original records it
    return target, reason
