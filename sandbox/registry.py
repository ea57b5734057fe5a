"""Named tasks and agents, found through Python entry points.

Task packages declare ``[project.entry-points."sandbox.tasks"]`` pointing at a function that
returns ``TaskSpec``s; agent packages declare ``"sandbox.agents"`` pointing at an
``AgentFactory``. The core never imports either by name, so third parties plug in the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, Callable, Protocol

import numpy as np

if TYPE_CHECKING:
    import gymnasium as gym

TASK_GROUP = "sandbox.tasks"
AGENT_GROUP = "sandbox.agents"


class Agent(Protocol):
    """Everything an agent does: see an observation, answer with an end-effector target."""

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None: ...

    def act(self, obs: dict[str, Any]) -> np.ndarray: ...


AgentFactory = Callable[..., Agent]
"""``factory(env, seed, **options) -> Agent``; the env is already built (its action space is
known); ``options`` are the user's ``--agent-option KEY=VALUE`` strings. A factory may have an
``observation_size(task_name)`` attribute giving the camera size it needs (None: no image),
which the evaluator uses unless the user sets an image size, and an
``observation_framing(task_name)`` attribute saying how such frames are framed
(``sandbox.render.FRAMINGS``), which it uses unless the user sets ``--framing``."""


@dataclass(frozen=True)
class TaskSpec:
    """A named, ready-to-run task: how to build its env and its scripted oracle."""

    name: str
    make_env: Callable[..., "gym.Env"]
    make_oracle: AgentFactory | None = None
    description: str = ""
    tags: tuple[str, ...] = field(default_factory=tuple)
    episode_seed: Callable[[int, int], int] | None = None
    """``f(base_seed, episode) -> seed`` for tasks with their own seed scheme (CLIPort's
    train-even / val-odd / test-odd+10000); None uses the evaluator's hashed seeds."""
    oracle_options: tuple[str, ...] = ()
    """The keyword options ``make_oracle`` takes (``--agent-option`` / ``--oracle-option``)."""


class UnknownNameError(KeyError):
    def __str__(self) -> str:  # KeyError quotes its message; show it plainly.
        return str(self.args[0])


_tasks: dict[str, TaskSpec] | None = None
_agents: dict[str, AgentFactory] | None = None


def tasks() -> dict[str, TaskSpec]:
    """All registered tasks by name (loaded once from entry points)."""
    global _tasks
    if _tasks is None:
        found: dict[str, TaskSpec] = {}
        for ep in entry_points(group=TASK_GROUP):
            for spec in ep.load()():
                if spec.name in found:
                    raise ValueError(f"task {spec.name!r} registered twice (by {ep.value})")
                found[spec.name] = spec
        _tasks = found
    return _tasks


def agents() -> dict[str, AgentFactory]:
    """All registered agent factories by name; ``oracle`` asks the task for its own."""
    global _agents
    if _agents is None:
        _agents = {ep.name: ep.load() for ep in entry_points(group=AGENT_GROUP)}
    return _agents


def get_task(name: str) -> TaskSpec:
    table = tasks()
    if name not in table:
        raise UnknownNameError(
            f"unknown task {name!r}; valid tasks: {', '.join(sorted(table))}"
        )
    return table[name]


def agent_names() -> list[str]:
    return sorted({"oracle", *agents()})


def make_agent(name: str, task: TaskSpec, env: "gym.Env", seed: int,
               options: dict[str, str] | None = None) -> Agent:
    """Build agent ``name`` for ``task`` on ``env``; errors list the valid names."""
    if name == "oracle":
        if task.make_oracle is None:
            raise UnknownNameError(f"task {task.name!r} has no scripted oracle")
        unknown = sorted(set(options or {}) - set(task.oracle_options))
        if unknown:
            valid = ", ".join(task.oracle_options) or "none"
            raise ValueError(f"the oracle of {task.name!r} does not take {unknown}; its options: "
                             f"{valid}")
        return task.make_oracle(env, seed, **(options or {}))
    table = agents()
    if name not in table:
        raise UnknownNameError(f"unknown agent {name!r}; valid agents: {', '.join(agent_names())}")
    return table[name](env, seed, **(options or {}))


_NO_PREFERENCE = object()


def _factory_hook(name: str, hook: str) -> Callable[[str], Any] | None:
    """An optional per-task question an agent's factory answers (``observation_size``,
    ``provenance``), or None when it has none (the oracle never does)."""
    factory = agents().get(name) if name != "oracle" else None
    return getattr(factory, hook, None)


def agent_observation_size(name: str, task_name: str) -> Any:
    """The image size agent ``name`` asks for on ``task_name``: (h, w), None for no image, or
    ``NO_PREFERENCE`` when the agent does not say (then the task's own size is used)."""
    ask = _factory_hook(name, "observation_size")
    return _NO_PREFERENCE if ask is None else ask(task_name)


NO_PREFERENCE = _NO_PREFERENCE


def agent_observation_framing(name: str, task_name: str) -> str | None:
    """How agent ``name`` wants frames of another aspect than the camera's framed on
    ``task_name`` (``sandbox.render.FRAMINGS``), or None when it does not say."""
    ask = _factory_hook(name, "observation_framing")
    return None if ask is None else ask(task_name)


def agent_provenance(name: str, task_name: str) -> dict[str, Any] | None:
    """What agent ``name`` loads on ``task_name`` (checkpoint folders, trained steps, weight
    hashes), for the run's metadata; None when the agent has no such record."""
    ask = _factory_hook(name, "provenance")
    return None if ask is None else ask(task_name)
