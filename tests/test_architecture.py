"""The package's shape: no import cycles among lfplay, lfplay.kernels and lfplay.rigs.

Every import statement counts, including those inside functions (a lazy import is still a
dependency). Modules are named as installed: kernels/ is lfplay.kernels, rigs/ is lfplay.rigs.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TREES = {"lfplay": ROOT / "lfplay", "lfplay.kernels": ROOT / "kernels", "lfplay.rigs": ROOT / "rigs"}


def modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in TREES.items():
        for f in folder.rglob("*.py"):
            rel = f.relative_to(folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            out[".".join([pkg, *parts])] = f
    return out


def _resolve(name: str, mods: dict) -> str | None:
    """The longest lfplay module that ``name`` names (a.b.c -> a.b.c, or a.b when c is an attribute)."""
    while name:
        if name in mods:
            return name
        name = name.rpartition(".")[0]
    return None


def import_graph() -> dict[str, set[str]]:
    mods = modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, f in mods.items():
        is_pkg = f.name == "__init__.py"
        base = mod if is_pkg else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    b = base
                    for _ in range(node.level - 1):
                        b = b.rpartition(".")[0]
                    src = f"{b}.{node.module}" if node.module else b
                else:
                    src = node.module or ""
                targets = [f"{src}.{a.name}" for a in node.names]
            for t in targets:
                r = _resolve(t, mods)
                if r and r != mod:
                    graph[mod].add(r)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_graph_sees_the_package():
    g = import_graph()
    assert "lfplay.playback.player" in g and "lfplay.kernels.planar" in g and "lfplay.rigs" in g
    assert "lfplay.asset.reader" in g["lfplay.playback.player"]


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_error_guards_around_own_modules():
    """A broken lfplay module must fail loudly, not turn into 'not supported'."""
    bad = []
    for mod, f in modules().items():
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Try) and any(
                isinstance(h.type, ast.Name) and h.type.id in ("ImportError", "ModuleNotFoundError") for h in node.handlers
            ):
                for sub in ast.walk(ast.Module(body=node.body, type_ignores=[])):
                    if isinstance(sub, (ast.Import, ast.ImportFrom)):
                        names = [a.name for a in sub.names] if isinstance(sub, ast.Import) else [sub.module or ""]
                        if sub.__class__ is ast.ImportFrom and sub.level or any(n.startswith("lfplay") for n in names):
                            bad.append(f"{f.relative_to(ROOT)}:{sub.lineno}")
    assert bad == []
