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


def test_the_flags_and_a_start_need_no_jax():
    """The CLI refuses a user's mistakes before any JAX work (a bad JAX_PLATFORMS is one
    line, not a traceback): the flags, the atlas's starts and step 0's types import no JAX."""
    import subprocess
    import sys

    code = ("import sys, nao_mjx.flags, nao_mjx.start, nao_mjx.record, nao_mjx.atlas; "
            "print('jax' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"
