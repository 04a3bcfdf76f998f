"""No import cycles in the package: the modules form a one-way graph (docs/architecture.md).

The graph is read from the source with ``ast``, every import counted wherever it stands (top
level, inside functions, under ``if``), so a lazy import cannot hide a cycle. ``from pkg import
name`` counts as an import of ``pkg.name`` when that is a module, else of ``pkg``. A package's
``__init__`` re-exporting its modules is an edge from the package to them, and a module is not
taken to import its own package.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "dogma_bench"


def _modules(root: Path) -> dict[str, Path]:
    mods = {}
    for path in root.rglob("*.py"):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


def import_graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    """Module -> the package modules it imports (anywhere in its source)."""
    mods = _modules(root)
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        is_package = path.name == "__init__.py"
        here = name.split(".") if is_package else name.split(".")[:-1]
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names if a.name in mods)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(here[: len(here) - node.level + 1] + ([node.module] if node.module else []))
                for alias in node.names:
                    if f"{base}.{alias.name}" in mods:
                        targets.add(f"{base}.{alias.name}")
                    elif base in mods:
                        targets.add(base)
        targets.discard(name)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    assert len(graph) > 50  # the whole package was read
    found = cycles(graph)
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


@pytest.mark.parametrize("upstream, downstream", [
    ("dogma_bench.sim", "dogma_bench.dogma"), ("dogma_bench.dogma", "dogma_bench.labels"),
    ("dogma_bench.labels", "dogma_bench.store"), ("dogma_bench.sim", "dogma_bench.store"),
    ("dogma_bench.dogma", "dogma_bench.store"), ("dogma_bench.sim", "dogma_bench.targets"),
    ("dogma_bench.models", "dogma_bench.metrics"), ("dogma_bench.evaluate", "dogma_bench.labels"),
])
def test_imports_run_one_way_along_the_pipeline(upstream, downstream):
    """``downstream`` reads what ``upstream`` made through its data, never through its code."""
    graph = import_graph()
    wrong = sorted(f"{m} -> {t}" for m, ts in graph.items() if m == downstream or m.startswith(downstream + ".")
                   for t in ts if t == upstream or t.startswith(upstream + "."))
    assert not wrong, f"{downstream} must not import {upstream}: " + ", ".join(wrong)


def test_the_cycle_finder_finds_cycles():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_lazy_imports_count(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.b import f\n")
    (pkg / "b.py").write_text("def f():\n    from pkg import a\n    return a\n")
    assert cycles(import_graph(pkg)) == [["pkg.a", "pkg.b"]]
