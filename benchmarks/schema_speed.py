"""Items per second of the task-schema check: the readers' compiled validator (``fastjsonschema``)
against other validators, on the same task file, measured in the same run.

Candidates: ``fastjsonschema`` (the schema compiled to Python code; what ``io.tasks`` uses to pass
good items), ``jsonschema_rs`` (a Rust validator, skipped when not installed) and ``jsonschema``
(Draft 7, which the readers keep for describing bad items; timed on the first ``--sample`` items
and scaled). Each candidate checks every item on its own, as the readers do (they report the index
of each bad item). ``ratio`` divides a candidate's time by fastjsonschema's.

    python benchmarks/schema_speed.py --tasks <root>/mp/explicit/asknav_train.json [--items 160000]
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vnla_tools.io.tasks import _item_schema, detect_task_format, item_is_valid, parse_task_json  # noqa: E402


def _time(check: Callable[[Any], Any], items: list[Any], repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for item in items:
            check(item)
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--tasks", type=Path, required=True, help="A task JSON file (e.g. a multi-priority train file)."
    )
    parser.add_argument("--items", type=int, default=0, help="Repeat the file's items up to this many (0: as is).")
    parser.add_argument("--sample", type=int, default=2000, help="Items jsonschema is timed on.")
    parser.add_argument("--repeats", type=int, default=3, help="Best of this many passes.")
    args = parser.parse_args()

    items = parse_task_json(args.tasks)
    kind = detect_task_format(items)
    if args.items > len(items):
        items = (items * (args.items // len(items) + 1))[: args.items]
    schema = _item_schema(kind)
    candidates: list[tuple[str, Callable[[Any], Any], int]] = [
        ("fastjsonschema", lambda item: item_is_valid(kind, item), len(items))
    ]
    if importlib.util.find_spec("jsonschema_rs"):
        import jsonschema_rs

        candidates.append(("jsonschema_rs", jsonschema_rs.validator_for(schema).is_valid, len(items)))
    import jsonschema

    candidates.append(("jsonschema", jsonschema.Draft7Validator(schema).is_valid, min(args.sample, len(items))))
    print(f"{args.tasks}: {kind}, {len(items)} items")
    print(f"{'checker':16} {'items/s':>12} {'s per file':>11} {'ratio':>7}")
    base = None
    for name, check, n in candidates:
        seconds = _time(check, items[:n], args.repeats) * len(items) / n
        base = seconds if base is None else base
        print(f"{name:16} {len(items) / seconds:12.0f} {seconds:11.2f} {seconds / base:7.2f}")


if __name__ == "__main__":
    main()
