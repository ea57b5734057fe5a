"""What an evaluation is asked to run (``EvalConfig``) and the checks that refuse an impossible
request before any episode runs or any file is written, naming what is wrong and what is valid.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from sandbox.env import check_image_size
from sandbox.perturb import PerturbationError
from sandbox.ray_cluster import DEFAULT_RETRIES, RayResources
from sandbox.registry import UnknownNameError, agent_names, check_agent_options, get_task
from sandbox.render import check_framing_name

TASK_DEFAULT = "default"
"""``EvalConfig.image_size`` for the task's own observation size (or the agent's choice)."""


class EvalConfigError(ValueError):
    """The evaluation was asked for something impossible (bad counts, sizes or names)."""


@dataclass(frozen=True)
class EvalConfig:
    tasks: tuple[str, ...]
    out: Path
    agent: str = "oracle"
    episodes: int = 10
    seed: int = 0
    workers: int = 1
    max_steps: int = 200
    image_size: tuple[int, int] | str | None = "default"  # TASK_DEFAULT: the task's own size
    framing: str | None = None                       # None: the agent's, else the default
    video: bool = True
    caption: bool = False
    progress: bool = True
    agent_options: tuple[tuple[str, str], ...] = ()   # (key, value) pairs for the factory
    suite: str | None = None                           # a named grid (sandbox.suites)
    agent_threads: int = 1          # torch threads per episode's agent, in every worker count
    resume: bool = False            # keep the episodes already in out/results.json
    ray: str | None = None          # run the episodes on Ray: "local", "auto" or HOST:PORT
    ray_cpus_per_task: float = 1.0  # each Ray actor's CPUs
    ray_gpus_per_task: float = 0.0  # each Ray actor's GPUs (agents sampling with device=cuda)
    ray_actors: int | None = None   # at most this many actors (None: as the cluster allows)
    ray_retries: int = DEFAULT_RETRIES  # reruns of an episode whose worker process died
    argv: tuple[str, ...] | None = field(default=None, compare=False)

    def ray_resources(self) -> RayResources:
        """Where the episodes run on Ray and what each actor asks for."""
        return RayResources(address=self.ray, cpus_per_task=self.ray_cpus_per_task,
                            gpus_per_task=self.ray_gpus_per_task, retries=self.ray_retries)


def check_config(config: EvalConfig) -> None:
    """Raise ``EvalConfigError`` or ``UnknownNameError`` (listing valid names) on bad input."""
    if not config.tasks:
        raise EvalConfigError("no task given")
    for name, value in (("episodes", config.episodes), ("workers", config.workers),
                        ("max_steps", config.max_steps), ("agent_threads", config.agent_threads)):
        if value <= 0:
            raise EvalConfigError(f"{name} must be positive, got {value}")
    if config.seed < 0:
        raise EvalConfigError(f"seed must be non-negative, got {config.seed}")
    if config.image_size not in (None, TASK_DEFAULT):
        try:
            check_image_size(config.image_size, "image size")
        except ValueError as e:
            raise EvalConfigError(str(e)) from e
    if config.framing is not None:
        try:
            check_framing_name(config.framing)
        except ValueError as e:
            raise EvalConfigError(str(e)) from e
    try:
        specs = [get_task(name) for name in config.tasks]
    except PerturbationError as e:    # a perturbed task name with a bad factor or level
        raise EvalConfigError(str(e)) from e
    if config.agent not in agent_names():
        raise UnknownNameError(
            f"unknown agent {config.agent!r}; valid agents: {', '.join(agent_names())}"
        )
    if config.agent == "oracle":
        missing = [s.name for s in specs if s.make_oracle is None]
        if missing:
            raise UnknownNameError(f"tasks without a scripted oracle: {', '.join(missing)}")
    check_ray_settings(config)
    try:  # a wrong --agent-option: refused before any episode runs or any file is written
        for spec in specs:
            check_agent_options(config.agent, spec, dict(config.agent_options))
    except ValueError as e:
        raise EvalConfigError(str(e)) from e


def check_ray_settings(config: EvalConfig) -> None:
    """The Ray settings make sense together (nothing is asked of Ray here)."""
    if config.ray is None:
        given = [name for name, value, default in (
            ("ray_cpus_per_task", config.ray_cpus_per_task, 1.0),
            ("ray_gpus_per_task", config.ray_gpus_per_task, 0.0),
            ("ray_actors", config.ray_actors, None),
            ("ray_retries", config.ray_retries, DEFAULT_RETRIES)) if value != default]
        if given:
            raise EvalConfigError(f"{', '.join(given)} without ray: give --ray local|auto|"
                                  f"HOST:PORT, or leave them out")
        return
    if config.workers != 1:
        raise EvalConfigError(f"--workers {config.workers} with --ray: local worker processes "
                              f"and Ray actors do not mix; the cluster's CPUs decide how many "
                              f"actors run (at most --ray-actors N)")
    if config.ray_actors is not None and config.ray_actors <= 0:
        raise EvalConfigError(f"ray_actors must be positive, got {config.ray_actors}")
    try:
        config.ray_resources()
    except ValueError as e:
        raise EvalConfigError(str(e)) from e
