"""The import graph: solvers <- adapters <- coupler, one way, and no cycle between modules.

Every ``import`` of the four packages is read from the source (module level and inside
functions alike, since a lazy import is still a dependency). The layers are fluid_mps and
structure_fem (plain numerics), adapters, coupler. The adapters' imports of the coupler that
predate this test are listed in KNOWN_UPWARD (moving them is the architecture issue's work):
the test fails on any new upward import, and on a listed one that has gone (so the list only
shrinks).
"""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LAYER = {"fluid_mps": 0, "structure_fem": 0, "adapters": 1, "coupler": 2}

KNOWN_UPWARD = {
    ("adapters.mps", "coupler.fluid_run"),
    ("adapters.beam", "coupler.structure_run"),
    ("adapters.beam", "coupler.scene"),
    ("adapters.external", "coupler.transport"),
    ("adapters.peer", "coupler.transport"),
    ("adapters.peer", "coupler.protocol"),
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules():
    return {_module_name(p): p for pkg in LAYER for p in (ROOT / pkg).rglob("*.py")}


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


def _layer(mod: str) -> int:
    return LAYER[mod.split(".")[0]]


def test_imports_run_one_way_down_the_layers():
    graph = import_graph()
    upward = {(a, b) for a, deps in graph.items() for b in deps if _layer(b) > _layer(a)}
    assert upward - KNOWN_UPWARD == set(), "new upward imports"
    assert KNOWN_UPWARD - upward == set(), "gone: remove these from KNOWN_UPWARD"
    # the numerics import nothing of the adapters or the coupler
    assert not [(a, b) for a, b in upward if _layer(a) == 0]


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
    """Control: the reader finds a relative import inside a function (the registry's lazy load)."""
    graph = import_graph()
    assert "adapters.mps" in graph["adapters.registry"]
    assert "coupler.fluid_run" in graph["adapters.mps"]
