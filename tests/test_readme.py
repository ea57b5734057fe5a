"""The README's Python snippets run as written: each ```python block in a fresh interpreter.

Shell commands sit in ```bash blocks and are not run here (they take minutes to hours).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.MULTILINE | re.DOTALL)


def _snippets() -> list[tuple[int, str]]:
    """(line number, code) of every ```python block in the README."""
    text = README.read_text(encoding="utf-8")
    return [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in _BLOCK.finditer(text)]


def test_the_readme_has_python_snippets():
    assert _snippets(), "README.md has no ```python block"


@pytest.mark.parametrize("line, code", [pytest.param(n, c, id=f"line-{n}") for n, c in _snippets()])
def test_readme_snippet_runs(line, code, tmp_path):
    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("PYOPENGL_PLATFORM", None)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    if out.returncode != 0:
        pytest.fail(f"README.md snippet at line {line} failed (exit {out.returncode}):\n\n"
                    f"{code}\n--- stderr ---\n{out.stderr}", pytrace=False)
