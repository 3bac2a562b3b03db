"""The package's shape, checked: imports run one way (no cycle, counting delayed imports inside
functions too), every import goes down the layer order of the packages, no private name is imported
from another module, every name one package takes from another is on that package's public face
(its ``__all__``) and the notebooks use only the faces, each package says which modules it holds,
and modules stay small."""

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
    "fruitapp.core.config": "every setting with its reason and its check, read in one file as `fruitapp config` "
                            "prints them",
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


def _outside_imports() -> list[tuple[str, str, str]]:
    """(where, module imported, name) for every name the package's modules, the benchmarks and the
    notebooks import from a module of another fruitapp package (tests may reach inside)."""
    import json

    found = []
    sources = list(PACKAGE.rglob("*.py")) + list((PACKAGE.parent / "bench").glob("*.py"))
    for path in sources:
        if path.name == "__init__.py":
            continue  # a face, not a user of one
        own = _module_name(path).split(".")[1] if path.is_relative_to(PACKAGE) and path.parent != PACKAGE else None
        for target, names in _imports(path):
            parts = target.split(".")
            if parts[0] == "fruitapp" and len(parts) > 2 and parts[1] != own:
                found += [(path.name, target, n) for n in names]
    for notebook in [*(PACKAGE.parent / "notebooks").glob("*.ipynb"), PACKAGE.parent / "app.ipynb"]:
        cells = json.loads(notebook.read_text(encoding="utf-8"))["cells"]
        code = "\n".join("".join(c["source"]) for c in cells if c["cell_type"] == "code")
        for node in ast.walk(ast.parse("\n".join(l for l in code.splitlines() if not l.lstrip().startswith("%")))):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("fruitapp"):
                found += [(notebook.name, node.module, a.name) for a in node.names]
    return found


def test_every_name_taken_from_another_package_is_on_its_public_face():
    import importlib

    missing = []
    for where, target, name in _outside_imports():
        parts = target.split(".")
        package = importlib.import_module(".".join(parts[:2])) if len(parts) > 1 else importlib.import_module(target)
        if name not in getattr(package, "__all__", ()):
            missing.append(f"{where}: {target}.{name} is not in {package.__name__}.__all__")
    assert missing == []


def test_the_notebooks_use_only_the_public_faces():
    inside = [f"{where}: from {target} import {name}" for where, target, name in _outside_imports()
              if where.endswith(".ipynb") and len(target.split(".")) > 2]
    assert inside == []


def test_each_face_names_what_its_package_holds():
    import importlib

    for package in ["fruitapp"] + [f"fruitapp.{p}" for p in LAYERS]:
        face = importlib.import_module(package)
        for name in face.__all__:
            assert getattr(face, name) is not None, f"{package}.{name}"
        doc = face.__doc__ or ""
        if package != "fruitapp":  # the docstring's list of modules is the folder's
            assert "Modules:" in doc, f"{package}: its docstring lists no modules"
            listed = {m.strip(" .") for m in doc.split("Modules:")[1].split(".")[0].split(",")}
            listed = {m.split(" ")[0] for m in listed}
            held = {p.stem for p in (PACKAGE / package.split(".")[1]).glob("*.py") if p.stem != "__init__"}
            assert listed == held, f"{package}: docstring lists {sorted(listed)}, folder holds {sorted(held)}"


def test_imports_inside_functions_say_why():
    """An import is at the top of its module unless a comment on it (or the line above) says why: a
    slow import (torch, plotly, ipywidgets, pycolmap...) the page or the command line starts without."""
    silent = []
    for path in PACKAGE.rglob("*.py"):
        lines = path.read_text(encoding="utf-8").splitlines()
        for node in ast.walk(ast.parse("\n".join(lines))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for inner in ast.walk(node):
                    if isinstance(inner, (ast.Import, ast.ImportFrom)):
                        here, above = lines[inner.lineno - 1], lines[inner.lineno - 2]
                        if "#" not in here and not above.strip().startswith("#"):
                            silent.append(f"{path.relative_to(PACKAGE)}:{inner.lineno}: {here.strip()}")
    assert silent == []
