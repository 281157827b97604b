"""No import circles among the project's modules: the AST of every ``.py`` file of the
project's packages is read — imports inside functions (the lazy ones) and under
``TYPE_CHECKING`` included — and the graph of module → imported project module must have
no cycle. ``from pkg import name`` counts as importing ``pkg.name`` when that is a module,
else ``pkg``; a module's implicit import of its own parent packages does not count (as in
import-linter's graph)."""

from __future__ import annotations

import ast
from pathlib import Path

from .conftest import ROOT

PACKAGES = ("bt_engine", "sim", "perception", "planners", "services", "experiments", "bench", "ltlfbt")

KNOWN_CYCLES: list[frozenset[str]] = []
"""Cycles known and left to their owners (each with a comment naming the owner); none today."""


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _project_modules() -> dict[str, Path]:
    return {_module(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _owner(name: str, modules: dict[str, Path]) -> str | None:
    """The project module ``name`` is, or is inside (``a.b.c`` → ``a.b`` when only that is one)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def _imports(mod: str, path: Path, modules: dict[str, Path]) -> set[str]:
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out |= {m for a in node.names if (m := _owner(a.name, modules))}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                m = f"{target}.{a.name}" if f"{target}.{a.name}" in modules else _owner(target, modules)
                if m:
                    out.add(m)
    out.discard(mod)
    return out


def import_graph() -> dict[str, set[str]]:
    """Project module → the project modules it imports anywhere in its file."""
    modules = _project_modules()
    return {m: _imports(m, p, modules) for m, p in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[frozenset[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = set()
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.add(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    out.append(frozenset(comp))
    return out


def test_the_checker_finds_a_cycle_and_reads_lazy_imports():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [frozenset("abc")]
    assert cycles({"a": {"b"}, "b": set()}) == []
    g = import_graph()
    assert "bt_engine.predicates" in g["bt_engine.monitor"]  # imported inside a function
    assert "bt_engine.nodes" in g["bt_engine.compiler"]  # from .nodes import …
    assert "bt_engine.export.btcpp" in g["bt_engine.export"]  # from .btcpp import …


def test_no_import_cycles_among_the_project_modules():
    found = cycles(import_graph())
    new = [sorted(c) for c in found if c not in KNOWN_CYCLES]
    assert not new, f"import cycles: {new}"
    gone = [sorted(c) for c in KNOWN_CYCLES if c not in found]
    assert not gone, f"known cycles no longer there (take them off KNOWN_CYCLES): {gone}"
