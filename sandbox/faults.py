"""Test hooks that make a process fail at a named point, as a crash or a bug there would:
``SANDBOX_KILL_AT=<stage>[:<n>]`` SIGKILLs it, ``SANDBOX_RAISE_AT=<stage>[:<n>]`` raises
``InjectedFault``, when ``stage`` is reached for the n-th time (n = 1 if omitted; counted per
process). Without the variables the points do nothing.

The stages: the boundaries of writing a dataset (``atomic-write``, ``shard-*``,
``finalize-*``, see ``tests/sandbox/test_generate_kill.py``) and ``episode-step`` (after each
step of an evaluation episode). The variables reach Ray workers too (``sandbox.ray_cluster``
forwards every ``SANDBOX_*`` variable).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from collections import Counter

KILL_AT_ENV = "SANDBOX_KILL_AT"
RAISE_AT_ENV = "SANDBOX_RAISE_AT"
_reached: Counter[tuple[str, str]] = Counter()


class InjectedFault(RuntimeError):
    """Raised by ``fault_point`` where ``SANDBOX_RAISE_AT`` asks for it."""


def _due(variable: str, stage: str) -> bool:
    wanted = os.environ.get(variable)
    if not wanted:
        return False
    name, _, n = wanted.partition(":")
    if name != stage:
        return False
    _reached[(variable, stage)] += 1
    return _reached[(variable, stage)] == int(n or 1)


def fault_point(stage: str) -> None:
    """Kill or raise here if the environment asks for it at ``stage`` (see the module). A kill
    in a worker process kills its parent (the main process) first, so the whole run dies
    there."""
    if _due(KILL_AT_ENV, stage):
        parent = mp.parent_process()
        if parent is not None and parent.pid is not None:
            os.kill(parent.pid, signal.SIGKILL)
        os.kill(os.getpid(), signal.SIGKILL)
    if _due(RAISE_AT_ENV, stage):
        raise InjectedFault(f"{RAISE_AT_ENV} asked for a fault at {stage!r}")
