"""The package's shape, checked: imports run one way (no cycle, counting delayed imports inside
functions too), every import goes down the layer order of the packages, no private name is imported
from another module, and modules stay small."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "fruitapp"
MAX_MODULE_LINES = 450
MAX_CLASS_LINES = 250
# Each package imports only from itself and the packages before it (docs/ARCHITECTURE.md draws the same).
LAYERS = ("core", "geometry", "inputs", "metrics", "synth", "segment", "track", "sfm", "count", "run", "adapt", "views", "app", "cli")
LONG_MODULES = {
    "fruitapp.core.types": "the whole data model that flows between the stages, meant to be read in one file",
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


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of the graph, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def _layer(module: str) -> int:
    """The rank of a module's package in LAYERS; the root package (its version, logger) counts as core."""
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 else 0


def _upward_imports(graph: dict[str, set[str]]) -> list[str]:
    return sorted(f"{m} imports {t}" for m, targets in graph.items() for t in targets
                  if m != "fruitapp" and _layer(t) > _layer(m))


def test_the_import_graph_has_no_cycle():
    cycle = _cycle(_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_every_module_lives_in_a_layer_package():
    assert [m for m in _graph() if m != "fruitapp" and m.split(".")[1] not in LAYERS] == []


def test_imports_go_down_the_layer_order():
    assert _upward_imports(_graph()) == []


def test_the_checks_catch_a_cycle_and_an_import_upwards():
    graph = _graph()
    graph["fruitapp.core.config"].add("fruitapp.app.controller")
    assert _upward_imports(graph) == ["fruitapp.core.config imports fruitapp.app.controller"]
    assert _cycle(graph) is not None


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
    assert "fruitapp.run.session" in graph["fruitapp.run.pipeline"]
    assert "fruitapp.segment.infer" in graph["fruitapp.run.stages"]


def test_classes_stay_small():
    over = []
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 > MAX_CLASS_LINES:
                over.append(f"{path.name}: {node.name} ({node.end_lineno - node.lineno + 1} lines)")
    assert over == []
