"""The house rules, kept by a machine: the import graph of ``sim``, ``sitl_bridge`` and ``agent`` read with ``ast``
(every import counts: at the top, inside a function, under ``TYPE_CHECKING``).

- no import circles;
- the layers: ``sim`` <- ``sitl_bridge`` <- ``agent`` (``sim`` imports neither of the others, ``sitl_bridge`` no
  ``agent``), and no module outside a ``testing`` package imports one (test tools are for tests and benches);
- no private name (``_name``) imported from another module, in the packages, the tests or the benches;
- no function over ``MAX_FUNCTION_LINES`` lines but the exceptions listed below, each with its reason (numba
  kernels, whose hot loops stay whole);
- no test or bench edits the import path, ``sys`` ``path`` (they run over the installed packages).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "sitl_bridge", "agent")
"""Lowest layer first: a package may import the ones before it, never the ones after."""
MAX_FUNCTION_LINES = 60
LONG_FUNCTIONS: dict[str, str] = {
    "sim.geometry.curved_or_box_hit": "numba kernel: the entry test of one ray against each primitive kind but "
                                      "the prism, one branch a kind, called per pixel per primitive; split, every "
                                      "call would cross a function boundary numba does not always inline",
    "sim.camera._render_one": "numba kernel: one camera's culling and per-pixel loop nest over its primitives, the "
                              "renderer's hot loop",
    "sim.planner.astar_grid": "numba kernel: A* with its binary heap written inline (numba has no heapq on arrays)",
}
"""Functions allowed over ``MAX_FUNCTION_LINES`` (``module.qualname``), each with its reason: numba kernels only."""


@dataclass
class Module:
    name: str
    path: Path
    tree: ast.Module
    imports: list[tuple[str, str | None, int]] = field(default_factory=list)
    """(module imported, name imported from it or None for ``import module``, line)."""


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def read_modules(folders=PACKAGES) -> dict[str, Module]:
    """Every module under ``folders`` (relative to the repository), by dotted name, with its imports resolved."""
    modules = {}
    for folder in folders:
        for path in sorted((ROOT / folder).rglob("*.py")):
            name = module_name(path)
            modules[name] = Module(name, path, ast.parse(path.read_text(), str(path)))
    for m in modules.values():
        package = m.name if m.path.name == "__init__.py" else m.name.rpartition(".")[0]
        for node in ast.walk(m.tree):
            if isinstance(node, ast.Import):
                m.imports += [(a.name, None, node.lineno) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                m.imports += [(base, a.name, node.lineno) for a in node.names]
    return modules


def target(modules: dict[str, Module], imported: str, name: str | None) -> str | None:
    """The project module an import reads (``from sim import world`` reads ``sim.world``), or None."""
    if name is not None and f"{imported}.{name}" in modules:
        return f"{imported}.{name}"
    return imported if imported in modules else None


def graph(modules: dict[str, Module]) -> dict[str, set[str]]:
    return {m.name: {t for imp, name, _ in m.imports if (t := target(modules, imp, name)) not in (None, m.name)}
            for m in modules.values()}


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges[child]))))
                elif child in on_stack:
                    low[v] = min(low[v], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def is_testing(name: str) -> bool:
    return "testing" in name.split(".")


def layer_breaks(modules: dict[str, Module]) -> list[str]:
    broken = []
    for m in modules.values():
        rank = PACKAGES.index(m.name.split(".")[0])
        for imported, name, line in m.imports:
            t = target(modules, imported, name)
            if t is None:
                continue
            if PACKAGES.index(t.split(".")[0]) > rank:
                broken.append(f"{m.path.relative_to(ROOT)}:{line}: {m.name} (layer {PACKAGES[rank]}) imports {t}")
            if is_testing(t) and not is_testing(m.name):
                broken.append(f"{m.path.relative_to(ROOT)}:{line}: {m.name} imports the test tools {t}")
    return broken


def private_imports(modules: dict[str, Module]) -> list[str]:
    """``from M import _name`` where M is a project module and ``_name`` is not a module of its own."""
    return [f"{m.path.relative_to(ROOT)}:{line}: {name} from {imported}"
            for m in modules.values() for imported, name, line in m.imports
            if name is not None and name.startswith("_") and not name.startswith("__")
            and imported.split(".")[0] in PACKAGES and f"{imported}.{name}" not in modules]


def long_functions(modules: dict[str, Module]) -> dict[str, int]:
    """``module.qualname`` -> lines (``def`` to its last line, decorators left out) of every function over the
    limit."""
    found = {}

    def visit(node, prefix: str, module: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                qual = f"{prefix}{child.name}"
                lines = child.end_lineno - child.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    found[f"{module}.{qual}"] = lines
                visit(child, f"{qual}.", module)
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.", module)
            else:
                visit(child, prefix, module)

    for m in modules.values():
        visit(m.tree, "", m.name)
    return found


def test_the_three_packages_have_no_import_circles():
    modules = read_modules()
    assert len(modules) > 50  # all of them read
    assert circles(graph(modules)) == []


def test_the_circle_finder_finds_a_circle_and_only_a_circle():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set(), "c": {"a", "b"}}) == []


def test_imports_keep_the_layers():
    assert layer_breaks(read_modules()) == []


def test_no_private_name_is_imported_from_another_module():
    modules = read_modules()
    assert private_imports(modules) == []
    for folder in ("tests", "bench"):
        for path in sorted((ROOT / folder).glob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            bad = [f"{path.name}:{n.lineno}: {a.name} from {n.module}" for n in ast.walk(tree)
                   if isinstance(n, ast.ImportFrom) and (n.module or "").split(".")[0] in PACKAGES
                   for a in n.names if a.name.startswith("_") and f"{n.module}.{a.name}" not in modules]
            assert bad == [], folder


def test_functions_are_short_but_the_listed_kernels():
    found = long_functions(read_modules())
    assert {k: v for k, v in found.items() if k not in LONG_FUNCTIONS} == {}
    stale = sorted(set(LONG_FUNCTIONS) - set(found))
    assert stale == [], "listed as long but no longer over the limit (take them off the list)"


def test_no_test_or_bench_edits_the_import_path():
    for folder in ("tests", "bench"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            edits = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Attribute) and n.attr == "path"
                     and isinstance(n.value, ast.Name) and n.value.id == "sys"]
            assert edits == [], f"{path.relative_to(ROOT)} edits the import path at lines {edits}"
