"""Write files under a temporary name and rename on success, so no reader sees half a file;
and the test hook that kills a process at a named point between such writes."""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import re
import signal
from collections import Counter
from pathlib import Path
from typing import Iterator

KILL_AT_ENV = "SANDBOX_KILL_AT"
_reached: Counter[str] = Counter()


def kill_point(stage: str) -> None:
    """A test hook, called at each stage boundary of writing a dataset: with
    ``SANDBOX_KILL_AT=<stage>[:<n>]`` set, the process SIGKILLs itself when ``stage`` is reached
    for the n-th time (n = 1 if omitted; counted per process), as a crash there would. In a
    worker process it kills its parent (the main process) first, so the whole run dies there.
    Without the variable it does nothing."""
    wanted = os.environ.get(KILL_AT_ENV)
    if not wanted:
        return
    name, _, n = wanted.partition(":")
    if name != stage:
        return
    _reached[stage] += 1
    if _reached[stage] == int(n or 1):
        parent = mp.parent_process()
        if parent is not None and parent.pid is not None:
            os.kill(parent.pid, signal.SIGKILL)
        os.kill(os.getpid(), signal.SIGKILL)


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
        kill_point("atomic-write")  # the temporary file complete, not yet renamed
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding=encoding, newline="\n")
    return Path(path)
