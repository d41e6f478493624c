"""No import circle among bankc's modules: each fact has one room, and the rooms import one way.

The graph is read from the source with ``ast`` (nothing is imported): every ``import`` and
``from ... import`` counts, at module level or inside a function, relative ones resolved. An
edge goes to the deepest bankc module the statement names (``from bankc import format`` is
``bankc.format``; ``from bankc.format import LAYOUT`` is ``bankc.format``). Entry points
(``bankc.backends`` in pyproject.toml) are looked up by name at run time and are no import.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Circles known and owned elsewhere, each with the reason it is still here. The test fails
#: when one of them is gone, too, so the entry is removed with the circle.
KNOWN: set = set()


def module_files(package_dir: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every .py file below ``package_dir`` (a package)."""
    base = package_dir.parent
    out = {}
    for path in sorted(package_dir.rglob("*.py")):
        parts = path.relative_to(base).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _deepest(name: str, modules) -> str | None:
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(package_dir: Path) -> dict[str, set[str]]:
    """Module -> the package's modules it imports (anywhere in its file)."""
    modules = module_files(package_dir)
    graph = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets = set()
        for node in ast.walk(ast.parse(path.read_text("utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets.update(_deepest(a.name, modules) for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = package.split(".")
                    base = ".".join(parts[:len(parts) - node.level + 1])
                    source = f"{base}.{node.module}" if node.module else base
                else:
                    source = node.module
                for a in node.names:
                    sub = f"{source}.{a.name}"
                    targets.add(sub if sub in modules else _deepest(source, modules))
        targets.discard(None)
        targets.discard(name)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One circle per strongly connected component of two or more modules, as a path that
    starts and ends at the component's first module in sorted order (Tarjan, then a walk)."""
    index, low, stack, on_stack, comps = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                comps.append(comp)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [_circle(graph, comp) for comp in comps]


def _circle(graph, comp: set[str]) -> list[str]:
    """A shortest path from the component's first module back to itself (breadth first)."""
    start = min(comp)
    previous, frontier = {}, [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & comp):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [start, *reversed(path[:-1]), start]
                if w not in previous:
                    previous[w] = v
                    nxt.append(w)
        frontier = nxt
    raise AssertionError(f"{comp} is no circle")


def test_no_import_circle_among_bankc_modules():
    found = cycles(import_graph(ROOT / "bankc"))
    new = [c for c in found if tuple(sorted(set(c))) not in KNOWN]
    assert not new, "import circles among bankc modules:\n" + "\n".join(" -> ".join(c) for c in new)
    gone = KNOWN - {tuple(sorted(set(c))) for c in found}
    assert not gone, f"these circles are dissolved: remove them from KNOWN: {sorted(gone)}"


def test_the_walk_sees_function_level_and_relative_imports(tmp_path):
    """The walker on a package written here: a circle through a function-level relative import
    and a ``from pkg import module`` is found and listed; the same package without it has none."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.sub import b\nimport os\n")
    (pkg / "sub" / "b.py").write_text("X = 1\n\ndef f():\n    from .c import Y\n    return Y\n")
    (pkg / "sub" / "c.py").write_text("def g():\n    from pkg import a\n    return a\n")
    graph = import_graph(pkg)
    assert graph["pkg.a"] == {"pkg.sub.b"} and graph["pkg.sub.b"] == {"pkg.sub.c"}
    assert cycles(graph) == [["pkg.a", "pkg.sub.b", "pkg.sub.c", "pkg.a"]]
    (pkg / "sub" / "c.py").write_text("import pkg.sub\nY = 2\n")
    assert cycles(import_graph(pkg)) == []
