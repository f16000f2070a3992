"""Subgoal language of the verbal advisors (docs/reference/oracles.md §2)."""

from __future__ import annotations

from collections.abc import Sequence
from itertools import groupby

from vnla_tools.nav.actions import DOWN, END, FIRST_GOAL, FORWARD, LEFT, RIGHT, UP

PHRASES = {LEFT: "turn left", RIGHT: "turn right", UP: "look up", DOWN: "look down", FORWARD: "go forward", END: "stop"}


def verbal_easy(actions: Sequence[int], keep_empty: bool = False) -> str:
    """One phrase per action joined by `` , ``; ``<ignore>`` gives an empty phrase (kept only in compat), ``<first_goal>`` none."""
    phrases = [PHRASES.get(a, "") for a in actions if a != FIRST_GOAL]
    if not keep_empty:
        phrases = [p for p in phrases if p]
    return " , ".join(phrases)


def verbal_hard(actions: Sequence[int], drop_repeats: bool = False) -> str:
    """Run-length grouped phrases: ``turn {30c} degrees left|right``, ``go forward {c} steps``.

    Other repeated actions (look up/down, stop) are emitted once per repetition, or dropped
    with ``drop_repeats`` (the original code's behaviour).
    """
    phrases: list[str] = []
    for action, group in groupby(actions):
        count = len(list(group))
        phrase = PHRASES.get(action, "")
        if not phrase:
            continue
        if count == 1:
            phrases.append(phrase)
        elif action in (LEFT, RIGHT):
            phrases.append(f"turn {30 * count} degrees {'left' if action == LEFT else 'right'}")
        elif action == FORWARD:
            phrases.append(f"go forward {count} steps")
        elif not drop_repeats:
            phrases.extend([phrase] * count)
    return " , ".join(phrases)


def verbalize(actions: Sequence[int], advisor: str, compat: bool = False) -> str:
    """Subgoal text of an advisor action list (``verbal_hard`` or ``verbal_easy``)."""
    if advisor == "verbal_hard":
        return verbal_hard(actions, drop_repeats=compat)
    return verbal_easy(actions, keep_empty=compat)
