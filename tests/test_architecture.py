"""The import graph of the installed package: no cycles, and every import points down the layers that
docs/architecture.md draws (rig facts -> model and signals -> drivers and sessions -> session analysis ->
acquisition -> CLI). Function-local imports count too: a cycle hidden in a function is still a cycle."""
from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

import labrig

PACKAGES = ("labrig", "labrig.drivers", "labrig.analysis")

#: (module prefix, layer); the longest matching prefix wins. A module may import its own layer or lower ones.
LAYERS = (
    ("labrig.errors", 0), ("labrig.rig", 0), ("labrig._json", 0),
    ("labrig.analysis.model", 1), ("labrig.analysis.signals", 1),
    ("labrig.drivers", 2), ("labrig.session", 2), ("labrig.config", 2),
    ("labrig.analysis", 3),
    ("labrig", 4),
    ("labrig.cli", 5), ("labrig.cli_model", 5), ("labrig.cli_analyze", 5), ("labrig.__main__", 5),
)
#: imports forbidden whatever the layers say: the two pure groups know nothing of each other
FORBIDDEN = (("labrig.analysis.model", "labrig.analysis.signals"), ("labrig.analysis.signals", "labrig.analysis.model"),
             ("labrig.analysis.model", "labrig.session"), ("labrig.analysis.signals", "labrig.session"))


def _modules() -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for pkg in PACKAGES:
        root = Path(importlib.import_module(pkg).__file__).parent
        for path in root.rglob("*.py"):
            rel = path.relative_to(root).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            name = ".".join([pkg, *parts])
            if any(name.startswith(other + ".") or name == other for other in PACKAGES if other != pkg
                   and other.startswith(pkg + ".")) and pkg == "labrig":
                continue  # labrig.drivers / labrig.analysis found under labrig's folder in a non-editable install
            mods[name] = path
    return mods


def _imports(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = name.split(".")
                keep = len(parts) - node.level + (1 if path.name == "__init__.py" else 0)
                base = ".".join(parts[:keep] + ([base] if base else []))
            targets = [base] + [f"{base}.{a.name}" for a in node.names]
        for t in targets:
            if t in mods and t != name and not name.startswith(t + ".") and not t.startswith(name + "."):
                out.add(t)
    return out


def _layer(name: str) -> int:
    best = max((p for p, _ in LAYERS if name == p or name.startswith(p + ".")), key=len)
    return dict(LAYERS)[best]


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    mods = _modules()
    assert "labrig.rig" in mods and "labrig.analysis.model.mechanism" in mods and "labrig.session.writer" in mods
    return {m: _imports(m, p, mods) for m, p in mods.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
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
                found.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_no_import_cycles(graph):
    assert _cycles(graph) == []


def test_every_import_points_down_the_layers(graph):
    upward = sorted((m, t) for m, ts in graph.items() for t in ts
                    if _layer(t) > _layer(m) and not (m == "labrig" or m.startswith("labrig.__init__")))
    assert upward == []


def test_the_pure_groups_stay_apart(graph):
    bad = sorted((m, t) for m, ts in graph.items() for t in ts for a, b in FORBIDDEN
                 if (m == a or m.startswith(a + ".")) and (t == b or t.startswith(b + ".")))
    assert bad == []


def test_the_checker_sees_a_cycle_and_an_upward_import():
    """The checks above can fail: a made-up graph with a cycle and a model module importing sessions."""
    made_up = {"labrig.analysis.model.a": {"labrig.session.reader"}, "labrig.session.reader": {"labrig.analysis.model.a"}}
    assert _cycles(made_up) == [["labrig.analysis.model.a", "labrig.session.reader"]]
    assert _layer("labrig.session.reader") > _layer("labrig.analysis.model.a")


def test_rig_imports_nothing_of_labrig_but_errors(graph):
    assert graph["labrig.rig"] <= {"labrig.errors"}
    assert labrig.__name__ == "labrig"
