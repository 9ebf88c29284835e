"""The house plan's contract (NOTES.md, "House plan"): the package's import graph, lazy
imports included, has no cycles, the entry points are imported by nothing else, and the
sizes a reader can take in at once hold (modules, functions, the CLI's orchestration)."""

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


# The house's size limits (issue 27): a module a reader takes in at once, a function that
# fits on a screen, the CLI's orchestration kept thin.
MAX_MODULE_LINES, MAX_FUNCTION_LINES, MAX_EVOLVE_LINES = 400, 60, 300


def test_modules_and_functions_stay_small():
    too_long = []
    for path in sorted(PACKAGE.glob("*.py")):
        text = path.read_text()
        lines = len(text.splitlines())
        limit = MAX_EVOLVE_LINES if path.stem == "evolve" else MAX_MODULE_LINES
        if lines > limit:
            too_long.append(f"{path.name}: {lines} lines (limit {limit})")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    too_long.append(f"{path.name}:{node.lineno} {node.name}: {length} lines")
    assert not too_long, too_long


def test_every_module_says_what_it_is_for():
    missing = [p.name for p in PACKAGE.glob("*.py")
               if p.stem != "__init__" and not ast.get_docstring(ast.parse(p.read_text()))]
    assert not missing, missing
