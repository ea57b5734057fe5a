"""One writer per output folder: an exclusive, non-blocking ``fcntl.flock`` on a lock file
inside it, which records the holder's pid.

    with output_lock(out):
        ...   # write into out; a second run into out is refused while this block runs

The kernel drops the lock when its holder exits (however it ends), so a killed run leaves no
stale lock behind: the lock file stays, and the next run takes it over. Spawned workers do not
inherit the lock's descriptor.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from pathlib import Path
from typing import Iterator

LOCK_NAME = ".sandbox.lock"
"""The lock file's name inside the output folder."""


class OutputBusyError(RuntimeError):
    """Another process is writing into the output folder."""


def _holder(fd: int) -> str:
    """The pid the holder wrote into the lock file (it writes it right after locking: wait a
    moment for it), or 'unknown'."""
    for _ in range(20):
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
        if text:
            return text
        time.sleep(0.01)
    return "unknown"


@contextlib.contextmanager
def output_lock(folder: str | os.PathLike) -> Iterator[Path]:
    """Hold the exclusive lock on ``folder`` (created if needed) for the block; raise
    ``OutputBusyError`` naming the holder's pid and the folder at once if another process holds
    it. Yields the lock file's path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputBusyError(
                f"{folder} is being written by another run (pid {_holder(fd)}, lock file "
                f"{path}); wait for it to finish or choose another output folder") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        try:
            yield path
        finally:
            os.ftruncate(fd, 0)   # no pid left behind for the next reader
    finally:
        os.close(fd)   # releases the lock
