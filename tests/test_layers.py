"""The package's layers: data flows one way, and no module imports itself back in a circle.

Every import the source holds is read, those inside functions included (a lazy import is still
a dependency). Importing ``a.b.c`` runs ``a/__init__`` and ``a/b/__init__`` first, so a module
also depends on the packages above it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import ioc_mujoco

ROOT = Path(ioc_mujoco.__file__).parent

# Rank of each layer; a module may import its own layer or lower ones, never a higher one.
LAYERS = {
    "errors": 0,
    "resources": 0,
    "columns": 0,
    "paper": 1,
    "scenario": 1,
    "arms": 2,
    "plants": 3,
    "control": 3,
    "run": 4,
    "logs": 5,
    "scenario_files": 6,
    "derive": 6,
    "api": 6,
    "batch": 6,
    "env": 6,
    "verdict": 6,
    "tools": 7,
    "cli": 8,
    "__main__": 8,
}
PURE = ("paper", "scenario")  # the paper's math and the schema: numpy and the standard library


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(("ioc_mujoco", *parts)).removesuffix(".__init__")
        out[name] = path
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:  # "from . import api": the module api
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in known else target)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    found = {m for m in found if m in known}
    for m in list(found):  # importing a.b.c runs a and a.b first
        parts = m.split(".")
        found.update(".".join(parts[:i]) for i in range(1, len(parts)))
    found.discard(name)
    return found & known


def _graph() -> dict[str, set[str]]:
    """Module -> the modules it imports. A subpackage's ``__init__`` may gather its own parts
    (they import it implicitly, which is no cycle in Python's sense); the root package may
    not, and imports only the base layer (its public names are resolved lazily, PEP 562)."""
    mods = _modules()
    graph = {m: _imports(m, p, set(mods)) for m, p in mods.items()}
    for m in graph:
        if m != "ioc_mujoco" and mods[m].name == "__init__.py":
            graph[m] = {d for d in graph[m] if not d.startswith(m + ".")}
    return graph


def test_the_root_package_loads_only_the_base_layer():
    mods = _modules()
    eager = set()
    for node in ast.parse(mods["ioc_mujoco"].read_text()).body:  # module level only
        if isinstance(node, ast.ImportFrom) and node.level:
            eager.add(node.module)
    assert eager <= {"resources", "errors"}, eager


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "<root>"


def test_every_module_has_a_layer():
    unplaced = sorted({_layer(m) for m in _graph()} - set(LAYERS) - {"<root>"})
    assert not unplaced, f"modules outside any layer: {unplaced}"


def test_imports_flow_down_the_layers():
    wrong = []
    for module, deps in _graph().items():
        if module == "ioc_mujoco":
            continue
        for dep in deps:
            if dep == "ioc_mujoco":
                continue
            if LAYERS[_layer(dep)] > LAYERS[_layer(module)]:
                wrong.append(f"{module} -> {dep}")
    assert not wrong, "imports against the layers:\n" + "\n".join(sorted(wrong))


def test_no_import_cycle():
    graph = _graph()
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_the_cycle_finder_finds_one(tmp_path, monkeypatch):
    """The check can fail: a graph with a loop is reported."""
    loop = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}
    monkeypatch.setattr(__import__(__name__), "_graph", lambda: loop)
    try:
        test_no_import_cycle()
    except AssertionError as exc:
        assert "['a', 'b', 'c']" in str(exc)
    else:
        raise AssertionError("a cycle went unnoticed")


def test_the_pure_layers_import_no_mujoco_files_or_rerun():
    allowed = {"numpy", "math", "copy", "dataclasses", "typing", "__future__", "collections"}
    for module, path in _modules().items():
        if _layer(module) not in PURE:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module]
            for n in names:
                assert n.split(".")[0] in allowed, f"{module} imports {n}"
