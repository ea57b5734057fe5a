"""Step reports of running episodes, from wherever they run to the progress bar: a throttle
(one report per episode's first step, then at most one every few seconds), a report that
sends them through a queue, and a thread in the main process that passes them on.

The queue is a ``multiprocessing`` queue for spawned workers or a ``ray.util.queue.Queue`` for
Ray actors: anything with ``put(item)`` and ``get(timeout=...)`` that raises ``queue.Empty``.
"""

from __future__ import annotations

import contextlib
import queue as _queue
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from sandbox.episode import EpisodeSpec

StepReport = Callable[[EpisodeSpec, int], None]
"""Called as an episode runs: (its spec, the steps it has taken so far)."""

StepSink = Callable[[str, int, int], None]
"""Hears (task, episode, steps so far) of running episodes, in the main process."""


class Throttle:
    """Passes on an episode's first step report, then at most one every ``every`` seconds
    (so reporting costs a clock read per step)."""

    def __init__(self, report: StepReport, every: float) -> None:
        self.report, self.every = report, every
        self._last = -float("inf")

    def __call__(self, spec: EpisodeSpec, steps: int) -> None:
        now = time.monotonic()
        if steps == 1 or now - self._last >= self.every:
            self._last = now
            self.report(spec, steps)


class QueueReport:
    """A worker's step reports, put into a queue as (task, episode, steps)."""

    def __init__(self, queue) -> None:
        self.queue = queue

    def __call__(self, spec: EpisodeSpec, steps: int) -> None:
        self.queue.put((spec.task, spec.episode, steps))


@contextlib.contextmanager
def relay(queue: Any, sink: StepSink) -> Iterator[None]:
    """A thread passing what arrives in ``queue`` to ``sink`` while the block runs; at the
    block's end it has passed everything that was put before."""
    stop = threading.Event()

    def drain() -> None:   # until told to stop and nothing is left (this side never writes)
        while True:
            try:
                item = queue.get(timeout=0.1)
            except _queue.Empty:
                if stop.is_set():
                    return
                continue
            sink(*item)

    thread = threading.Thread(target=drain, name="eval-steps", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=10)
