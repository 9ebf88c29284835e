"""The house plan's contract (NOTES.md, "House plan"): the package's import graph, lazy
imports included, has no cycles, and the entry points are imported by nothing else."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "nao_mjx"
ENTRY_POINTS = {"evolve"}  # command lines only: nothing builds on them


def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports (``from nao_mjx import x``, ``from
    nao_mjx.x import ...``, ``import nao_mjx.x``), anywhere in its source."""
    modules = {p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    graph = {}
    for name in modules:
        found = set()
        for node in ast.walk(ast.parse((PACKAGE / f"{name}.py").read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                if node.module == "nao_mjx":
                    found |= {a.name for a in node.names if a.name in modules}
                elif node.module.startswith("nao_mjx."):
                    found.add(node.module.split(".")[1])
            elif isinstance(node, ast.Import):
                found |= {a.name.split(".")[1] for a in node.names
                          if a.name.startswith("nao_mjx.")}
        graph[name] = found & modules - {name}
    return graph


def test_the_import_graph_has_no_cycles():
    graph = import_graph()
    state = {}

    def visit(node, path):
        state[node] = "open"
        for nxt in sorted(graph[node]):
            assert state.get(nxt) != "open", f"import cycle: {' -> '.join(path + [nxt])}"
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])


def test_nothing_imports_an_entry_point():
    graph = import_graph()
    users = {m: sorted(n for n in graph if m in graph[n]) for m in ENTRY_POINTS}
    assert users == {m: [] for m in ENTRY_POINTS}
