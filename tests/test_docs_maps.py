"""The architecture maps stay complete: the README's names every module of its folder, and
docs/architecture.md gives every module a row of its table."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sandbox", "tasks", "agents")


def _modules() -> dict[str, list[str]]:
    """folder/ -> the module names in it (``__init__`` only where it holds code)."""
    out: dict[str, list[str]] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            folder = path.parent.relative_to(ROOT).as_posix() + "/"
            out.setdefault(folder, []).append(path.stem)
    return {d: [m for m in ms if m != "__init__"] or ["__init__"] for d, ms in out.items()}


def test_the_readme_map_names_every_module():
    readme = (ROOT / "README.md").read_text()
    block = readme.split("## Architecture", 1)[1].split("```", 2)[1]
    listed: dict[str, set[str]] = {}
    folder = None
    for line in block.splitlines():
        if line and not line.startswith(" "):
            folder = line.split()[0]
            listed[folder] = set()
        elif folder is not None:
            listed[folder] |= {w.strip(",") for w in line.split()}
    missing = {d: sorted(set(ms) - listed.get(d, set())) for d, ms in _modules().items()}
    assert not {d: ms for d, ms in missing.items() if ms}, missing
    gone = {d: sorted(names - set(_modules().get(d, ()))) for d, names in listed.items()
            if d in _modules()}
    assert not {d: ms for d, ms in gone.items() if ms}, f"the map names modules that are gone: {gone}"


def test_the_architecture_page_has_a_row_for_every_module():
    page = (ROOT / "docs" / "architecture.md").read_text()
    rows: set[str] = set()
    context = ""
    for line in page.splitlines():
        heading = re.match(r"### `(\w+)/`", line)
        sub = re.match(r"`(\w+)/`[,:]", line)
        if heading:
            context = heading.group(1) + "/"
        elif sub and context.startswith("agents/"):
            context = "agents/" + sub.group(1) + "/"
        elif row := re.match(r"\| `([\w/]+\.py)` \|", line):
            rows.add(context + row.group(1))
    wanted = {f"{d}{m}.py" for d, ms in _modules().items() for m in ms if m != "__init__"}
    assert not sorted(wanted - rows), sorted(wanted - rows)
