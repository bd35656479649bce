"""The package's import graph: no cycle between msxfer's modules, counting the imports inside functions
too, and layers that import only downward (the rig layer never imports the pipeline).

The graph is read from the source (``ast``), so an import a test run never reaches counts as well.
Importing ``a.b.c`` runs the package ``a.b`` first: an importer outside ``a.b`` depends on it too.
Imports under ``if TYPE_CHECKING:`` never run and are not counted."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "msxfer"


def _module(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _packages(name: str) -> list[str]:
    """``a.b.c`` -> ``["a", "a.b"]``."""
    parts = name.split(".")
    return [".".join(parts[:k]) for k in range(1, len(parts))]


def _imported(node: ast.AST, package: str, modules: set[str]) -> list[str]:
    """The package's modules an ``import`` / ``from ... import`` node names (a name imported from a
    package may be its submodule)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            up = package.split(".")[:len(package.split(".")) - node.level + 1]
            base = ".".join(up + ([base] if base else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
    out = []
    for n in names:
        while n and n not in modules:
            n = n.rpartition(".")[0]
        if n:
            out.append(n)
    return out


def _imports(root: Path, path: Path, modules: set[str]) -> set[str]:
    """What module ``path`` imports from the package, at any depth (functions, branches)."""
    me = _module(root, path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out, todo = set(), list(ast.parse(path.read_text(encoding="utf-8")).body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            todo.extend(node.orelse)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            for n in _imported(node, package, modules):
                out.add(n)  # and the packages above it that are not already running
                out.update(p for p in _packages(n) if p not in _packages(me) + [me])
        else:
            todo.extend(ast.iter_child_nodes(node))
    out.discard(me)
    return out


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module -> the package's modules it imports, for the package at ``root``."""
    files = sorted(root.rglob("*.py"))
    modules = {_module(root, p) for p in files}
    return {_module(root, p): _imports(root, p, modules) for p in files}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = stack[stack.index(v):]
            del stack[stack.index(v):]
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    """The modules ``start`` imports, directly or through others."""
    seen, todo = set(), [start]
    while todo:
        for w in graph.get(todo.pop(), ()):
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    return import_graph(PACKAGE)


def test_msxfer_has_no_import_cycle(graph):
    assert "msxfer.footlock" in graph["msxfer.rig"]  # imports inside functions are read
    assert cycles(graph) == []


def test_the_rig_layer_never_reaches_the_pipeline(graph):
    rig = [m for m in graph if m == "msxfer.rig" or m.startswith("msxfer.rig.")]
    assert len(rig) >= 10
    for m in rig:
        above = reachable(graph, m) & {"msxfer.pipeline", "msxfer.checkpoint", "msxfer.batch", "msxfer.cli"}
        assert not above, f"{m} imports {sorted(above)}"


def test_the_checker_finds_a_cycle_through_a_function_and_a_package(tmp_path):
    """The checks above would fail on the shapes they guard against: ``a`` importing ``b`` inside a
    function while ``b`` imports ``a``; and a module importing ``pkg.leaf`` (which runs ``pkg``)
    while ``pkg`` imports it back. A ``TYPE_CHECKING`` import is no cycle."""
    root = tmp_path / "demo"
    (root / "pkg").mkdir(parents=True)
    files = {"__init__.py": "", "a.py": "def f():\n    from . import b\n", "b.py": "from .a import f\n",
             "c.py": "from .pkg.leaf import x\n", "pkg/__init__.py": "def g():\n    from ..c import x\n",
             "pkg/leaf.py": "x = 1\n",
             "d.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .e import y\n",
             "e.py": "from .d import TYPE_CHECKING\n"}
    for name, text in files.items():
        (root / name).write_text(text)
    g = import_graph(root)
    assert g["demo.c"] == {"demo.pkg", "demo.pkg.leaf"} and g["demo.pkg.leaf"] == set()
    assert cycles(g) == [["demo.a", "demo.b"], ["demo.c", "demo.pkg"]]
    assert reachable(g, "demo.c") == {"demo.c", "demo.pkg", "demo.pkg.leaf"}
