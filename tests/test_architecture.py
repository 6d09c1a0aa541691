"""The package's shape: no import cycles among lfplay, lfplay.kernels and lfplay.rigs, and
imports that point one way through the layers of ``LAYERS``.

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


def import_records(mods: dict[str, Path] | None = None) -> dict[str, list[tuple[str, str | None]]]:
    """Per module, each lfplay import as (module it loads, name taken from it or None): ``import
    a.b`` and ``from a import b`` of a module b give (a.b, None); ``from a.b import c`` of an
    attribute c gives (a.b, "c")."""
    mods = modules() if mods is None else mods
    out: dict[str, list[tuple[str, str | None]]] = {m: [] for m in mods}
    for mod, f in mods.items():
        is_pkg = f.name == "__init__.py"
        base = mod if is_pkg else mod.rpartition(".")[0]
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [(a.name, None) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    b = base
                    for _ in range(node.level - 1):
                        b = b.rpartition(".")[0]
                    src = f"{b}.{node.module}" if node.module else b
                else:
                    src = node.module or ""
                targets = [(f"{src}.{a.name}", a.name) for a in node.names]
            for t, name in targets:
                r = _resolve(t, mods)
                if r and r != mod:
                    out[mod].append((r, None if r == t else name))
    return out


def import_graph() -> dict[str, set[str]]:
    return {m: {t for t, _ in recs} for m, recs in import_records().items()}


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


# ---------------------------------------------------------------------------------- layers
# Lowest first. A module may import modules of its own component and of any component in a
# lower layer, never upwards and never a sibling component of its own layer (capture, importers
# and playback are side by side: none imports another). A component is a list of module-name
# prefixes ("lfplay.geometry" covers lfplay.geometry.*); "lfplay" alone is the package's
# __init__ (the public API). Every module must fall in exactly one component.
LAYERS: list[dict[str, tuple[str, ...]]] = [
    {"foundation": ("lfplay.errors", "lfplay.limits", "lfplay.validate")},
    {"rigs": ("lfplay.rigs",)},
    {"geometry": ("lfplay.geometry",), "probe_format": ("lfplay.probe_format",)},
    {"asset": ("lfplay.asset",)},
    {"runtime": ("lfplay.warp_init", "lfplay.device", "lfplay.parallel", "lfplay.kernel_cache")},
    {"kernels": ("lfplay.kernels",)},
    {"depth": ("lfplay.depth",)},
    {"capture": ("lfplay.capture",), "importers": ("lfplay.importers",), "playback": ("lfplay.playback",)},
    {"eval": ("lfplay.eval",), "reference": ("lfplay.reference",)},
    {"api": ("lfplay",), "warmup": ("lfplay.warmup",)},
    {"demo": ("lfplay.demo", "lfplay.demo_objects"), "viewer": ("lfplay.viewer",)},
    {"cli": ("lfplay.cli",)},
]

# lfplay.reference is the NumPy twin the tests hold the kernels and playback's host code to: it
# may import its own modules, data classes from these modules (anything they define) ...
REFERENCE_DATA = ("lfplay.geometry.camera", "lfplay.geometry.pose", "lfplay.geometry.surfaces",
                  "lfplay.playback.search_settings")
# ... and plain constants (UPPER_CASE names, ``from MODULE import NAME``) from these modules and
# their submodules, so that a shared bug cannot hide in code both sides run.
REFERENCE_CONSTANTS = ("lfplay.kernels", "lfplay.asset.depth")

# lfplay.kernels is Warp code only: besides itself it may import Warp's one initialisation.
KERNELS_MAY_IMPORT = ("lfplay.kernels", "lfplay.warp_init")


def _covers(prefix: str, mod: str) -> bool:
    return mod == prefix if prefix == "lfplay" else mod == prefix or mod.startswith(prefix + ".")


def place(mod: str, layers=LAYERS) -> tuple[int, str] | None:
    """(layer index, component) of ``mod``: the component with the longest prefix that covers it."""
    best = None
    for i, layer in enumerate(layers):
        for comp, prefixes in layer.items():
            for p in prefixes:
                if _covers(p, mod) and (best is None or len(p) > best[2]):
                    best = (i, comp, len(p))
    return None if best is None else best[:2]


def layer_violations(graph: dict[str, set[str]], layers=LAYERS) -> list[str]:
    """Every import of ``graph`` that points upwards or to a sibling component, and every module
    no component covers, as readable lines (empty: the graph keeps the layers)."""
    bad = []
    for mod in sorted(graph):
        here = place(mod, layers)
        if here is None:
            bad.append(f"{mod}: in no layer (add it to LAYERS)")
            continue
        for dep in sorted(graph[mod]):
            there = place(dep, layers)
            if there is None:
                continue  # reported as a module of its own
            if there[0] > here[0]:
                bad.append(f"{mod} ({here[1]}) imports {dep} ({there[1]}): a higher layer")
            elif there[0] == here[0] and there[1] != here[1]:
                bad.append(f"{mod} ({here[1]}) imports {dep} ({there[1]}): a sibling of the same layer")
    return bad


def only_imports(graph: dict[str, set[str]], package: str, allowed: tuple[str, ...]) -> list[str]:
    """Imports by ``package``'s modules of anything outside ``allowed`` (prefixes)."""
    return [f"{m} imports {d}" for m in sorted(graph) if _covers(package, m)
            for d in sorted(graph[m]) if not any(_covers(a, d) for a in allowed)]


def reference_violations(records: dict[str, list[tuple[str, str | None]]], data=REFERENCE_DATA,
                         constants=REFERENCE_CONSTANTS) -> list[str]:
    """Imports by lfplay.reference of anything but itself, the data modules and constants."""
    bad = []
    for mod in sorted(records):
        if not _covers("lfplay.reference", mod):
            continue
        for dep, name in records[mod]:
            if _covers("lfplay.reference", dep) or dep in data:
                continue
            if any(_covers(c, dep) for c in constants) and name is not None and name.isupper():
                continue
            bad.append(f"{mod} imports {dep}{'' if name is None else '.' + name}")
    return bad


def test_every_module_has_a_layer():
    assert [line for line in layer_violations({m: set() for m in modules()})] == []


def test_imports_point_down_the_layers():
    assert layer_violations(import_graph()) == []


def test_capture_and_playback_do_not_import_each_other():
    g = import_graph()
    both = [f"{m} -> {d}" for m in g for d in g[m]
            if {place(m)[1], place(d)[1]} == {"capture", "playback"}]
    assert both == []


def test_kernels_import_only_kernels_and_warp_init():
    assert only_imports(import_graph(), "lfplay.kernels", KERNELS_MAY_IMPORT) == []


def test_reference_imports_only_data_and_constants():
    assert reference_violations(import_records()) == []


def test_depth_estimation_is_a_stage_of_its_own():
    """Capture and the importers share depth estimation from lfplay.depth, below both."""
    g = import_graph()
    assert "lfplay.depth.estimate" in g["lfplay.capture.pack"] and "lfplay.depth.estimate" in g["lfplay.importers.common"]


def test_layer_checker_finds_bad_imports():
    layers = [{"low": ("x.low",)}, {"a": ("x.a",), "b": ("x.b",)}, {"top": ("x.top",)}]
    good = {"x.low.m": set(), "x.a.m": {"x.low.m", "x.a.n"}, "x.a.n": set(), "x.b.m": {"x.low.m"},
            "x.top.m": {"x.a.m", "x.b.m"}}
    assert layer_violations(good, layers) == []
    bad = dict(good, **{"x.low.m": {"x.top.m"}, "x.a.n": {"x.b.m"}, "x.stray": set()})
    assert layer_violations(bad, layers) == [
        "x.a.n (a) imports x.b.m (b): a sibling of the same layer",
        "x.low.m (low) imports x.top.m (top): a higher layer",
        "x.stray: in no layer (add it to LAYERS)",
    ]
    assert only_imports({"k.a": {"k.b", "w"}, "k.b": {"z"}}, "k", ("k", "w")) == ["k.b imports z"]


def test_reference_checker_finds_bad_imports():
    recs = {
        "lfplay.reference.common": [
            ("lfplay.reference.fill", "extend"),         # its own
            ("lfplay.geometry.camera", "Camera"),        # a data class
            ("lfplay.kernels.common", "FAR_DEPTH"),      # a constant
            ("lfplay.kernels.common", "blend"),          # kernel code
            ("lfplay.kernels.common", None),             # the kernel module itself
            ("lfplay.playback.state", "sanitize_depth"),  # the host code it checks
        ],
        "lfplay.playback.state": [("lfplay.kernels.common", "blend")],  # not the reference's concern
    }
    assert reference_violations(recs) == [
        "lfplay.reference.common imports lfplay.kernels.common.blend",
        "lfplay.reference.common imports lfplay.kernels.common",
        "lfplay.reference.common imports lfplay.playback.state.sanitize_depth",
    ]
