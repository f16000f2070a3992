"""The package's imports point one way (README "Layers"): no import loop, no import of a higher layer."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "vnla_tools"

# Lowest first; a module may import its own layer and the ones before it.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("vnla_tools", "errors", "episodes", "camera", "threads", "io", "validate", "info"),
    ("nav",),
    ("tasks", "com", "metrics"),
    ("world",),
    ("dataroot",),
    ("agent",),
    ("report",),
    ("pipeline", "reproduce"),
)
LAYER_OF = {name: k for k, names in enumerate(LAYERS) for name in names}


def module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(tree: ast.AST, modules: set[str]) -> set[str]:
    """Package modules a module imports anywhere in its body (function-level imports included)."""
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.split(".")[0] == "vnla_tools")
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "vnla_tools":
            assert node.level == 0, "relative import"
            subs = {f"{node.module}.{a.name}" for a in node.names} & modules
            found.update(subs or {node.module})
    return found


def import_graph(package: Path = PACKAGE) -> dict[str, set[str]]:
    """module -> package modules it imports."""
    paths = sorted(package.rglob("*.py"))
    modules = {module_name(p, package) for p in paths}
    return {module_name(p, package): imported(ast.parse(p.read_text(encoding="utf-8")), modules) for p in paths}


def layer(module: str) -> int:
    parts = module.split(".")
    top = parts[1] if len(parts) > 1 else parts[0]
    if top not in LAYER_OF:
        pytest.fail(f"{module} is in no layer: add {top!r} to LAYERS")
    return LAYER_OF[top]


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    return sorted(f"{m} -> {d}" for m, deps in graph.items() for d in deps if layer(d) > layer(m))


def import_loops(graph: dict[str, set[str]]) -> list[list[str]]:
    """One loop per strongly connected set of modules (Tarjan), each as a path back to its start."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    loops: list[list[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if dep not in index:
                visit(dep)
                low[node] = min(low[node], low[dep])
            elif dep in stack:
                low[node] = min(low[node], index[dep])
        if low[node] == index[node]:
            members = []
            while True:
                top = stack.pop()
                members.append(top)
                if top == node:
                    break
            if len(members) > 1 or node in graph.get(node, ()):
                loops.append(sorted(members))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return loops


def test_no_import_loop() -> None:
    assert import_loops(import_graph()) == []


def test_no_import_from_a_lower_layer_to_a_higher_one() -> None:
    assert upward_imports(import_graph()) == []


def test_the_checks_catch_a_loop_and_an_upward_import(tmp_path: Path) -> None:
    package = tmp_path / "vnla_tools"
    (package / "io").mkdir(parents=True)
    (package / "agent").mkdir()
    (package / "__init__.py").write_text("")
    (package / "io" / "__init__.py").write_text("")
    (package / "agent" / "__init__.py").write_text("")
    (package / "io" / "reader.py").write_text("def f():\n    from vnla_tools.agent.a import x\n")
    (package / "agent" / "a.py").write_text("from vnla_tools.agent import b\n")
    (package / "agent" / "b.py").write_text("import vnla_tools.agent.a\n")
    graph = import_graph(package)
    assert import_loops(graph) == [["vnla_tools.agent.a", "vnla_tools.agent.b"]]
    assert upward_imports(graph) == ["vnla_tools.io.reader -> vnla_tools.agent.a"]
