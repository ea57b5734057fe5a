"""The code's structure, checked on the code itself: the layering contracts (pyproject's
``[tool.importlinter]``: sandbox <- tasks <- agents, and the stages inside agents), no import
circles, no long functions, and no imports hidden inside functions."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sandbox", "tasks", "agents")
MAX_FUNCTION_LINES = 85


def _modules() -> dict[str, ast.Module]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = ast.parse(path.read_text(), str(path))
    return out


def _imports(tree: ast.Module) -> set[str]:
    """The modules ``tree`` imports when it runs (``if TYPE_CHECKING:`` blocks left out)."""
    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
                   and "TYPE_CHECKING" in ast.unparse(block.test)
                   for n in ast.walk(block)}
    found = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return found


def test_the_layering_contracts_hold():
    lint = Path(sys.executable).with_name("lint-imports")
    run = subprocess.run([str(lint), "--config", str(ROOT / "pyproject.toml")], cwd=ROOT,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "0 broken" in run.stdout


def test_no_module_imports_itself_through_others():
    modules = _modules()
    graph = {m: sorted(d for d in _imports(t) if d in modules and d != m)
             for m, t in modules.items()}
    # a package's __init__ importing its own submodules is how a package exposes them
    graph = {m: [d for d in ds if not d.startswith(m + ".")] for m, ds in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in graph[m]:
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (cycle := visit(d)):
                return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in graph:
        if m not in state and (cycle := visit(m)):
            pytest.fail("import circle: " + " -> ".join(cycle))


def test_no_function_is_longer_than_a_screen():
    long = [f"{m}:{n.lineno} {n.name} ({n.end_lineno - n.lineno + 1} lines)"
            for m, tree in _modules().items() for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
            and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES]
    assert not long, long


def test_imports_inside_functions_are_only_optional_heavy_ones_with_a_reason():
    """An import made inside a function hides a dependency; the only ones allowed are of
    optional or slow-to-import libraries, each with its reason in a comment (on its line or
    the line above its block of imports)."""
    hidden = []
    for m, tree in _modules().items():
        path = ROOT / Path(*m.split("."))
        path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
        lines = path.read_text().splitlines()
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    i = node.lineno - 2              # over the block of imports it is in
                    while i > 0 and lines[i].strip().startswith(("import ", "from ")):
                        i -= 1
                    if "#" not in lines[node.lineno - 1] and not lines[i].strip().startswith("#"):
                        hidden.append(f"{m}:{node.lineno} {lines[node.lineno - 1].strip()}")
    assert not hidden, hidden
