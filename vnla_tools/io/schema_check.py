"""A fast yes/no checker compiled from the JSON Schema subset the task schemas use.

``jsonschema`` needs about a millisecond per task item (too slow for 160k-item training files), so
items are first checked with a compiled predicate; only items it rejects go through ``jsonschema``
for the located error message. The subset: ``type`` (object, array, string, integer, number,
boolean), ``required``, ``properties``, ``dependencies`` (list form), ``items`` (one schema),
``minItems``, ``maxItems``, ``minLength``, ``minimum``; annotations are ignored. Any other keyword
is refused at compile time, so the two checkers cannot silently disagree.
"""

from __future__ import annotations

from typing import Any, Callable

Check = Callable[[Any], bool]
_ANNOTATIONS = {"description", "title", "$schema", "$id", "definitions"}


def _is_integer(x: Any) -> bool:
    return (type(x) is int) or (type(x) is float and x.is_integer())


_TYPES: dict[str, Check] = {
    "object": lambda x: type(x) is dict,
    "array": lambda x: type(x) is list,
    "string": lambda x: type(x) is str,
    "integer": _is_integer,
    "number": lambda x: type(x) in (int, float),
    "boolean": lambda x: type(x) is bool,
}


def compile_schema(schema: dict[str, Any]) -> Check:
    """Compile a schema (the subset above) into a predicate equivalent to ``jsonschema`` validity."""
    unknown = set(schema) - _ANNOTATIONS - {"type", "required", "properties", "dependencies", "items",
                                             "minItems", "maxItems", "minLength", "minimum"}
    if unknown:
        raise ValueError(f"schema keyword(s) not supported by the fast checker: {sorted(unknown)}")
    checks: list[Check] = []
    if "type" in schema:
        checks.append(_TYPES[schema["type"]])
    if "required" in schema:
        required = tuple(schema["required"])
        checks.append(lambda x: type(x) is not dict or all(k in x for k in required))
    if "properties" in schema:
        props = {k: compile_schema(v) for k, v in schema["properties"].items()}
        checks.append(lambda x: type(x) is not dict or all(c(x[k]) for k, c in props.items() if k in x))
    if "dependencies" in schema:
        deps = {k: tuple(v) for k, v in schema["dependencies"].items()}
        checks.append(lambda x: type(x) is not dict or all(all(d in x for d in v) for k, v in deps.items() if k in x))
    if "items" in schema:
        item = compile_schema(schema["items"])
        checks.append(lambda x: type(x) is not list or all(item(v) for v in x))
    if "minItems" in schema:
        low = schema["minItems"]
        checks.append(lambda x: type(x) is not list or len(x) >= low)
    if "maxItems" in schema:
        high = schema["maxItems"]
        checks.append(lambda x: type(x) is not list or len(x) <= high)
    if "minLength" in schema:
        shortest = schema["minLength"]
        checks.append(lambda x: type(x) is not str or len(x) >= shortest)
    if "minimum" in schema:
        least = schema["minimum"]
        checks.append(lambda x: type(x) not in (int, float) or x >= least)
    return lambda x: all(c(x) for c in checks)
