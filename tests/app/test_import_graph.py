"""The import graph: numerics <- adapters <- coupling engine <- application, one way, no cycle.

Every ``import`` of the four packages is read from the source (module level and inside
functions alike, since a lazy import is still a dependency). The layers, bottom up:

0. ``fluid_mps``, ``structure_fem``: plain numerics
1. ``adapters``: one participant per solver, the builders from a scene section, the mapping
2. ``coupler.wire``: the wire protocol and transport
3. ``coupler.schemes``: coupling schemes, accelerators, participant handles
4. ``coupler.runtime``, ``coupler.io``: the peer loop and signals; output and checkpoints
5. ``coupler.runs``: the run drivers (fluid-only, structure-only, coupled, the launcher)
6. ``mpsfem``: scene parsing, command line, plots, studies, analysis, verification

A module may import its own layer or the ones below. A package's ``__init__`` (``coupler``
holds the version only) belongs to no layer. Imports that still run upward are listed in
KNOWN_UPWARD: the test fails on a new one and on a listed one that has gone (the list only
shrinks).
"""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("fluid_mps", "structure_fem", "adapters", "coupler", "mpsfem")
LAYER = {"fluid_mps": 0, "structure_fem": 0, "adapters": 1, "coupler.wire": 2, "coupler.schemes": 3,
         "coupler.runtime": 4, "coupler.io": 4, "coupler.runs": 5, "mpsfem": 6}

KNOWN_UPWARD: set = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules():
    return {_module_name(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}


def _resolve(name: str, known) -> str | None:
    """The project module ``name`` refers to (a package's attribute import maps to the package)."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def import_graph():
    """{module: {imported project module, ...}} over fluid_mps, structure_fem, adapters, coupler."""
    mods = _modules()
    graph = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        package = name if is_pkg else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")
                    up = up[:len(up) - (node.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                # "from pkg import mod" depends on pkg.mod; "from pkg import name" on pkg
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            for t in targets:
                m = _resolve(t, mods)
                if m and m != name:
                    deps.add(m)
        graph[name] = deps
    return graph


def _layer(mod: str) -> int | None:
    """The layer of a module (None for a package __init__ outside every layer: ``coupler``)."""
    while mod:
        if mod in LAYER:
            return LAYER[mod]
        mod = mod.rpartition(".")[0]
    return None


def test_every_module_has_a_layer():
    """A new sub-package of coupler must be given its place above (or this test fails)."""
    loose = [m for m in _modules() if _layer(m) is None and m != "coupler"]
    assert loose == []


def test_imports_run_one_way_down_the_layers():
    graph = import_graph()
    upward = {(a, b) for a, deps in graph.items() for b in deps
              if None not in (_layer(a), _layer(b)) and _layer(b) > _layer(a)}
    assert upward - KNOWN_UPWARD == set(), "new upward imports"
    assert KNOWN_UPWARD - upward == set(), "gone: remove these from KNOWN_UPWARD"
    # the numerics import nothing of the adapters or the coupler
    assert not [(a, b) for a, b in upward if _layer(a) == 0]


def test_adapters_never_import_the_coupler():
    graph = import_graph()
    assert [(a, b) for a, deps in graph.items() if a.startswith("adapters") for b in deps
            if b.split(".")[0] == "coupler"] == []


def test_no_import_cycle_between_modules():
    """No cycle once the listed upward imports are left out (they are the only ones that close
    a loop through the coupler, which drives the adapters)."""
    graph = {a: {b for b in deps if (a, b) not in KNOWN_UPWARD} for a, deps in import_graph().items()}
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif state.get(nxt) is None:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if state.get(node) is None:
            visit(node, [])
    assert cycles == []


def test_the_graph_sees_lazy_and_relative_imports():
    """Control: the reader finds a relative import inside a function (adapters/base.py's state
    codec) and an absolute one inside a function (the launcher's signals)."""
    graph = import_graph()
    assert "adapters.statecodec" in graph["adapters.base"]
    assert "coupler.runtime.signals" in graph["coupler.runs.fluid"]
