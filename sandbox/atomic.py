"""Write files under a temporary name and rename on success, so no reader sees half a file."""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path
from typing import Any, Iterator

from sandbox.faults import fault_point

# atomic_path's temporary names: ".<stem>.<pid>.tmp<suffix>"
_TEMPORARY = re.compile(r"^\..+\.\d+\.tmp(\.[^.]*)?$")


def is_temporary(path: str | os.PathLike) -> bool:
    """Whether ``path`` is named as :func:`atomic_path`'s temporary files are."""
    return bool(_TEMPORARY.match(Path(path).name))


def remove_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files that writers killed before their rename left in ``folder``
    (not below it); returns them. Only for a folder no other process writes now."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = [p for p in sorted(folder.iterdir()) if is_temporary(p) and not p.is_dir()]
    for p in removed:
        p.unlink(missing_ok=True)
    return removed


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary sibling of ``path`` (same suffix) to write; rename it over ``path``
    when the block succeeds, delete it when the block raises."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        fault_point("atomic-write")  # the temporary file complete, not yet renamed
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding=encoding, newline="\n")
    return Path(path)



@contextlib.contextmanager
def figure_png(path: str | os.PathLike, **subplots: Any) -> Iterator[tuple[Any, Any]]:
    """``(fig, axes)`` of ``plt.subplots(**subplots)`` for the block to draw on; after it the
    figure is laid out tight and written to ``path`` as PNG atomically; closed in any case."""
    import matplotlib  # heavy: loaded only where a figure is written

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # after choosing the headless backend

    fig, axes = plt.subplots(**subplots)
    try:
        yield fig, axes
        fig.tight_layout()
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
