"""Evaluation on a Ray cluster: episodes run in actors, results and videos come back to the
driver, which writes them where a local run does.

Each actor is one process with an ``EpisodeRunner``: one env and renderer per task, and the
agent's weights loaded once (the agent factories cache them per process), so an actor runs
episode after episode as a local worker does. The driver hands each free actor the next
episode; every episode builds its agent afresh from its own seed, so the ``per_episode``
entries are those of ``--workers 1`` whatever the completion order. The actors write videos
into a temporary folder of their own machine and send the bytes back: no shared file system
is needed.

Failures: an actor whose process dies (killed, out of memory, its node lost) is restarted and
its episode run again, up to ``retries`` times; an episode that raises stops the run with its
error (``EpisodeError``, naming the task, the episode and its seed), after the finished
episodes' results are written.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sandbox.atomic import atomic_path
from sandbox.episode import EpisodeSpec
from sandbox.eval_config import EvalConfig
from sandbox.episode_runner import AgentBuildError, EpisodeError, EpisodeRunner, video_name
from sandbox.ray_cluster import RayResources, capacity, connected, progress_queue
from sandbox.step_reports import QueueReport, StepSink, Throttle, relay


class EpisodeActor:
    """A Ray actor's state: its runner and a folder for the videos it has not sent yet."""

    def __init__(self, config: EvalConfig, every: float = 0.0) -> None:
        self._videos = Path(tempfile.mkdtemp(prefix="sandbox-eval-videos-"))
        self._every = every
        self.runner = EpisodeRunner(config, None, video_dir=self._videos)

    def run(self, spec: EpisodeSpec, queue=None) -> dict[str, Any]:
        """The episode's result, with its video's bytes as ``video_bytes``; its step reports
        go into ``queue`` (given with every call, not to the constructor, so that a restarted
        actor needs nothing the driver might have dropped)."""
        if queue is not None and self.runner.on_step is None:
            self.runner.on_step = Throttle(QueueReport(queue), self._every)
        result = self.runner(spec)
        name = result["entry"]["video"]
        if name is not None:
            path = self._videos / name
            result["video_bytes"] = path.read_bytes()
            path.unlink()
        return result

    def close(self) -> None:
        self.runner.close()
        shutil.rmtree(self._videos, ignore_errors=True)


def iter_results_ray(config: EvalConfig, specs: list[EpisodeSpec],
                     on_step: StepSink | None = None,
                     every: float = 0.0) -> Iterator[dict[str, Any]]:
    """Each episode's result as it finishes, run on the cluster at ``config.ray``; its video
    is already written into ``config.out``. ``on_step`` hears the running episodes' steps."""
    if not specs:
        return
    resources = config.ray_resources()
    with connected(resources) as ray:
        count = min(len(specs), capacity(ray, resources), config.ray_actors or len(specs))
        queue = None if on_step is None else progress_queue()
        reporting = contextlib.nullcontext() if queue is None else relay(queue, on_step)
        try:
            with reporting:
                yield from _dispatch(ray, config, resources, specs, count, queue, every)
        finally:
            if queue is not None:
                queue.shutdown()


def _dispatch(ray, config: EvalConfig, resources: RayResources, specs: list[EpisodeSpec],
              count: int, queue, every: float) -> Iterator[dict[str, Any]]:
    """``count`` actors, each given the next episode as it finishes one."""
    actor_class = ray.remote(EpisodeActor).options(
        **resources.options(), max_restarts=resources.retries,
        max_task_retries=resources.retries)
    actors = [actor_class.remote(config, every) for _ in range(count)]
    todo = list(reversed(specs))
    running: dict[Any, tuple[Any, EpisodeSpec]] = {}

    def submit(actor) -> None:
        if todo:
            spec = todo.pop()
            running[actor.run.remote(spec, queue)] = (actor, spec)

    try:
        for actor in actors:
            submit(actor)
        while running:
            (ref,), _ = ray.wait(list(running), num_returns=1)
            actor, spec = running.pop(ref)
            result = _fetch(ray, ref, spec, resources)
            _write_video(Path(config.out), spec, result)
            submit(actor)
            yield result
    finally:
        _stop(ray, actors)


def _stop(ray, actors: list[Any]) -> None:
    """Close the actors (their envs and video folders), then end them."""
    closing = [actor.close.remote() for actor in actors]
    with contextlib.suppress(Exception):   # a dead or busy actor is ended all the same
        ray.wait(closing, num_returns=len(closing), timeout=10)
    for actor in actors:
        ray.kill(actor)


def _fetch(ray, ref, spec: EpisodeSpec, resources: RayResources) -> dict[str, Any]:
    """The episode's result, or its error raised here under a name that says which it was."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as e:
        cause = e.cause   # the episode's own error, raised in the actor
        if isinstance(cause, (EpisodeError, AgentBuildError)):
            raise type(cause)(f"{cause} (on Ray; the worker's traceback is above)") from e
        raise EpisodeError(f"episode {spec.episode} of task {spec.task!r} (seed {spec.seed}) "
                           f"failed on Ray: {type(cause).__name__}: {cause}") from e
    except ray.exceptions.RayActorError as e:
        raise EpisodeError(
            f"episode {spec.episode} of task {spec.task!r} (seed {spec.seed}): the Ray worker "
            f"running it died {resources.retries + 1} times (the last: "
            f"{type(e).__name__}); see the cluster's logs (e.g. out of memory)") from e


def _write_video(out: Path, spec: EpisodeSpec, result: dict[str, Any]) -> None:
    """The video the actor sent, written into ``out`` (replacing one of the other outcome)."""
    data = result.pop("video_bytes", None)
    name = result["entry"]["video"]
    if data is None or name is None:
        return
    with atomic_path(out / name) as tmp:
        Path(tmp).write_bytes(data)
    success = bool(result["entry"]["success"])
    (out / video_name(spec.task, spec.episode, not success)).unlink(missing_ok=True)
