"""The package's shape, checked: imports run one way (no cycle, counting delayed imports inside
functions too), no private name is imported from another module, and modules stay small."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "fruitapp"
MAX_MODULE_LINES = 450
MAX_CLASS_LINES = 250
LONG_MODULES = {
    "fruitapp.cli": "one subcommand per function plus the argument parser; splitting it would scatter the help",
    "fruitapp.types": "the whole data model that flows between the stages, meant to be read in one file",
}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(imported module, names) for every import in the file, at any depth."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append((target, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            found.extend((a.name, []) for a in node.names)
    return found


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for module, path in modules.items():
        for target, names in _imports(path):
            for candidate in [f"{target}.{n}" for n in names] + [target]:
                if candidate in modules and candidate != module:
                    # importing a package's own submodules from its __init__ is not a cycle of code
                    if not (path.name == "__init__.py" and candidate.startswith(module + ".")):
                        graph[module].add(candidate)
                    break
    return graph


def test_the_import_graph_has_no_cycle():
    graph = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


def test_no_private_name_is_imported_from_another_module():
    offenders = []
    for path in list(PACKAGE.rglob("*.py")) + list((PACKAGE.parent / "bench").glob("*.py")):
        for target, names in _imports(path):
            if target.startswith("fruitapp"):
                offenders += [f"{path.name}: {target}.{n}" for n in names if n.startswith("_") and n != "__version__"]
    assert offenders == []


def test_modules_stay_small_or_say_why():
    long = {_module_name(p): len(p.read_text(encoding="utf-8").splitlines()) for p in PACKAGE.rglob("*.py")}
    over = {m: n for m, n in long.items() if n > MAX_MODULE_LINES and m not in LONG_MODULES}
    assert over == {}, f"modules over {MAX_MODULE_LINES} lines: {over}"


def test_the_graph_sees_delayed_imports():
    # pipeline imports session at the top and stages.model_signature imports segment.infer inside a function
    graph = _graph()
    assert "fruitapp.session" in graph["fruitapp.pipeline"]
    assert "fruitapp.segment.infer" in graph["fruitapp.stages"]


def test_classes_stay_small():
    over = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > MAX_CLASS_LINES:
                over.append(f"{path.name}: {node.name} ({node.end_lineno - node.lineno + 1} lines)")
    assert over == []
