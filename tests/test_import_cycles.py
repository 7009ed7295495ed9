"""No import cycle in `src/verifly`: the layout must show the architecture.

The import graph is read from the source with `ast` (not by importing it): every
`import` and `from ... import` of a verifly module, at module level or inside a function
(a function-level import is how a cycle hides), except those under `if TYPE_CHECKING:`,
which never run. `from a.b import c` is an edge to `a.b.c` when that is a module, else to
`a.b`. A depth-first search written here finds every back edge, i.e. every cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import verifly

Graph = dict[str, set[str]]


def _modules(root: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every .py file under the package folder `root`."""
    out: dict[str, Path] = {}
    for f in sorted(root.rglob("*.py")):
        parts = list(f.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = f
    return out


def _type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def _imported(node: ast.AST, package: str, modules: dict[str, Path]) -> set[str]:
    """The verifly modules one import statement names."""
    out: set[str] = set()
    if isinstance(node, ast.Import):
        out.update(a.name for a in node.names if a.name in modules)
    elif isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:
            parts = package.split(".")
            parts = parts[: len(parts) - (node.level - 1)]
            base = ".".join(parts + ([node.module] if node.module else []))
        for a in node.names:
            full = f"{base}.{a.name}"
            if full in modules:
                out.add(full)
            elif base in modules:
                out.add(base)
    return out


def import_graph(root: Path) -> Graph:
    """module -> the verifly modules it imports when it runs."""
    modules = _modules(root)
    graph: Graph = {}
    for name, f in modules.items():
        package = name if f.name == "__init__.py" else name.rpartition(".")[0]
        edges: set[str] = set()
        todo: list[ast.AST] = [ast.parse(f.read_text(encoding="utf-8"), str(f))]
        while todo:
            node = todo.pop()
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.If) and _type_checking(child):
                    todo.extend(child.orelse)  # the `if` body never runs
                    continue
                edges |= _imported(child, package, modules)
                todo.append(child)
        edges.discard(name)
        graph[name] = edges
    return graph


def find_cycles(graph: Graph) -> list[list[str]]:
    """Every cycle a depth-first search closes (a back edge), as [a, b, ..., a]."""
    on_stack: list[str] = []
    state: dict[str, str] = {}  # "open" while on the stack, then "done"
    cycles: list[list[str]] = []

    def visit(u: str) -> None:
        state[u] = "open"
        on_stack.append(u)
        for v in sorted(graph.get(u, ())):
            if state.get(v) == "open":
                cycles.append([*on_stack[on_stack.index(v) :], v])
            elif v not in state:
                visit(v)
        on_stack.pop()
        state[u] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m)
    return cycles


def test_the_search_finds_a_cycle_through_a_function_level_import(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.sub import b\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from ..c import g\n    return g\n")
    (pkg / "c.py").write_text("import pkg.a\ndef g():\n    return 1\n")
    (pkg / "d.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import e\n"
    )
    (pkg / "e.py").write_text("from pkg import d\n")
    graph = import_graph(pkg)
    assert graph["pkg.a"] == {"pkg.sub.b"}
    assert graph["pkg.sub.b"] == {"pkg.c"}  # relative, inside a function
    assert graph["pkg.d"] == set()  # only under TYPE_CHECKING
    assert find_cycles(graph) == [["pkg.a", "pkg.sub.b", "pkg.c", "pkg.a"]]


def test_verifly_has_no_import_cycle() -> None:
    root = Path(verifly.__file__).parent
    graph = import_graph(root)
    assert "verifly.controller.pilot" in graph and len(graph) > 50  # the real package
    cycles = find_cycles(graph)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)
