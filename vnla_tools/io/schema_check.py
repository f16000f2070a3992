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
# The keyword group that constrains instances of each type (``minimum`` applies to integers too).
_GROUP_OF_TYPE = {"object": "object", "array": "array", "string": "string", "integer": "number", "number": "number"}


def _guarded(is_type: Check, inner: Check) -> Check:
    """``inner`` applied only to values of the type ``is_type`` accepts (others pass)."""
    return lambda x: not is_type(x) or inner(x)


def _all_of(checks: list[Check]) -> Check:
    if len(checks) == 1:
        return checks[0]
    first, *rest = checks
    if len(rest) == 1:
        second = rest[0]
        return lambda x: first(x) and second(x)
    return lambda x: all(c(x) for c in checks)


def _properties(props: tuple[tuple[str, Check], ...]) -> Check:
    def check(x: dict) -> bool:
        for key, sub in props:
            if key in x and not sub(x[key]):
                return False
        return True

    return check


def compile_schema(schema: dict[str, Any]) -> Check:
    """Compile a schema (the subset above) into a predicate equivalent to ``jsonschema`` validity."""
    unknown = set(schema) - _ANNOTATIONS - {"type", "required", "properties", "dependencies", "items",
                                             "minItems", "maxItems", "minLength", "minimum"}
    if unknown:
        raise ValueError(f"schema keyword(s) not supported by the fast checker: {sorted(unknown)}")
    # Each keyword constrains only instances of one JSON type; it is grouped under that type.
    by_type: dict[str, list[Check]] = {"object": [], "array": [], "string": [], "number": []}
    if "required" in schema:
        required = frozenset(schema["required"])
        by_type["object"].append(lambda x: x.keys() >= required)
    if "properties" in schema:
        by_type["object"].append(_properties(tuple((k, compile_schema(v)) for k, v in schema["properties"].items())))
    if "dependencies" in schema:
        deps = tuple((k, frozenset(v)) for k, v in schema["dependencies"].items())
        by_type["object"].append(lambda x: all(x.keys() >= v for k, v in deps if k in x))
    if "items" in schema:
        item = compile_schema(schema["items"])
        by_type["array"].append(lambda x: all(map(item, x)))
    if "minItems" in schema:
        low = schema["minItems"]
        by_type["array"].append(lambda x: len(x) >= low)
    if "maxItems" in schema:
        high = schema["maxItems"]
        by_type["array"].append(lambda x: len(x) <= high)
    if "minLength" in schema:
        shortest = schema["minLength"]
        by_type["string"].append(lambda x: len(x) >= shortest)
    if "minimum" in schema:
        least = schema["minimum"]
        by_type["number"].append(lambda x: x >= least)
    if "type" in schema:
        # The type check runs first, so only the keywords of that type can apply, unguarded.
        kind = schema["type"]
        return _all_of([_TYPES[kind], *by_type.get(_GROUP_OF_TYPE.get(kind, ""), [])])
    guarded: list[Check] = []
    for name, group in by_type.items():
        if group:
            inner, is_type = _all_of(group), _TYPES[name]
            guarded.append(_guarded(is_type, inner))
    return _all_of(guarded) if guarded else (lambda x: True)
