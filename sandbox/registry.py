"""Named tasks and agents, found through Python entry points.

Task packages declare ``[project.entry-points."sandbox.tasks"]`` pointing at a function that
returns ``TaskSpec``s; agent packages declare ``"sandbox.agents"`` pointing at an
``AgentFactory`` (``sandbox.agent``); a plain function there is wrapped in a
``FunctionFactory``. The core never imports either by name, so third parties plug in the same
way. ``Agent``, ``AgentFactory`` and ``NO_PREFERENCE`` are re-exported from ``sandbox.agent``.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from functools import partial
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any, Callable

from sandbox.agent import (NO_PREFERENCE, Agent, AgentFactory, FunctionFactory, as_agent,
                           first_doc_line)
from sandbox.perturb import FACTORS, check_levels, levels_text, parse_levels

if TYPE_CHECKING:
    import gymnasium as gym

__all__ = ["NO_PREFERENCE", "Agent", "AgentFactory", "FrozenMapping", "TaskSpec",
           "UnknownNameError", "agent_description", "agent_names", "agent_observation_framing",
           "agent_observation_size", "agent_provenance", "agents", "check_agent_options",
           "get_task", "make_agent", "tasks"]

TASK_GROUP = "sandbox.tasks"
AGENT_GROUP = "sandbox.agents"
ORACLE = "oracle"
PERTURB_SEPARATOR = "@"

OracleFactory = Callable[..., Agent]
"""``make_oracle(env, seed, **options) -> Agent``: a task's scripted oracle."""


class FrozenMapping(Mapping):
    """A read-only, hashable copy of a mapping (values must be hashable to hash it)."""

    def __init__(self, items: Mapping[str, Any] | None = None) -> None:
        self._items = dict(items or {})

    def __getitem__(self, key: str) -> Any:
        return self._items[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __hash__(self) -> int:
        return hash(tuple(sorted(self._items.items())))

    def __repr__(self) -> str:
        return f"FrozenMapping({self._items!r})"


@dataclass(frozen=True)
class TaskSpec:
    """A named, ready-to-run task: how to build its env and its scripted oracle, and the
    defaults that go with the task (its family, its camera frames, the planning loop a
    planning agent runs on it unless told otherwise)."""

    name: str
    make_env: Callable[..., "gym.Env"]
    make_oracle: OracleFactory | None = None
    description: str = ""
    tags: tuple[str, ...] = field(default_factory=tuple)
    episode_seed: Callable[[int, int], int] | None = None
    """``f(base_seed, episode) -> seed`` for tasks with their own seed scheme (CLIPort's
    train-even / val-odd / test-odd+10000); None uses the evaluator's hashed seeds."""
    oracle_options: tuple[str, ...] = ()
    """The keyword options ``make_oracle`` takes (``--agent-option`` / ``--oracle-option``)."""
    family: str = ""
    """The environment family (``language_table``, ``cliport``): tasks of one family share a
    scene, an action space and an agent's checkpoints."""
    image_size: tuple[int, int] | None = None
    """The observation frames' (height, width) by default; None: the task does not say (its
    ``make_env``'s own default applies)."""
    framing: str | None = None
    """How frames of another aspect than the camera's are framed by default
    (``sandbox.render.FRAMINGS``); None: the task does not say."""
    agent_defaults: Mapping[str, Any] = field(default_factory=FrozenMapping)
    """The planning loop a planning agent uses on this task unless overridden (``mode``,
    ``horizon``, ``execute``); read it with ``default_config()``."""
    perturb: Mapping[str, int] = field(default_factory=FrozenMapping)
    """The perturbation factors above level 0 its envs run with (``sandbox.perturb``); a
    task named ``BASE@factor=level[+factor=level]`` is BASE with these."""
    base: str | None = None
    """For a perturbed task, the unperturbed task's name: episodes are seeded as its are, so
    episode i of both has the same scene and instruction."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "agent_defaults", FrozenMapping(self.agent_defaults))
        object.__setattr__(self, "perturb", FrozenMapping(self.perturb))

    def default_config(self) -> dict[str, Any]:
        """A fresh copy of ``agent_defaults``, free to change."""
        return dict(self.agent_defaults)


class UnknownNameError(KeyError):
    def __str__(self) -> str:  # KeyError quotes its message; show it plainly.
        return str(self.args[0])


_tasks: dict[str, TaskSpec] | None = None
_agents: dict[str, AgentFactory] | None = None


def named_entry_points(group: str, what: str) -> dict[str, Any]:
    """The items (each with a ``name``) that the functions registered under entry-point
    ``group`` return, by name; ``what`` names them in the error for a name registered twice."""
    found: dict[str, Any] = {}
    for ep in entry_points(group=group):
        for item in ep.load()():
            if item.name in found:
                raise ValueError(f"{what} {item.name!r} registered twice (by {ep.value})")
            found[item.name] = item
    return found


def tasks() -> dict[str, TaskSpec]:
    """All registered tasks by name (loaded once from entry points)."""
    global _tasks
    if _tasks is None:
        _tasks = named_entry_points(TASK_GROUP, "task")
    return _tasks


def _as_factory(obj: Any, where: str) -> AgentFactory:
    if isinstance(obj, AgentFactory):
        return obj
    if callable(obj):               # an old-style plugin: factory(env, seed, **options)
        return FunctionFactory(obj)
    raise TypeError(f"agent entry point {where} is neither an AgentFactory nor callable")


def agents() -> dict[str, AgentFactory]:
    """All registered agent factories by name; ``oracle`` asks the task for its own."""
    global _agents
    if _agents is None:
        _agents = {ep.name: _as_factory(ep.load(), ep.value)
                   for ep in entry_points(group=AGENT_GROUP)}
    return _agents


def get_task(name: str) -> TaskSpec:
    """The task ``name``: a registered one, or ``BASE@factor=level[+factor=level]``, the
    registered task BASE under those perturbations (``sandbox.perturb.FACTORS``)."""
    table = tasks()
    if name in table:
        return table[name]
    base, sep, levels = name.partition(PERTURB_SEPARATOR)
    if sep and base in table:
        return perturbed(table[base], parse_levels(levels), name)
    raise UnknownNameError(
        f"unknown task {name!r}; valid tasks: {', '.join(sorted(table))} (and any of them "
        f"perturbed, e.g. {sorted(table)[0]}{PERTURB_SEPARATOR}lighting=2; `sandbox list` "
        f"shows the factors)"
    )


def perturbed(spec: TaskSpec, levels: Mapping[str, int], name: str | None = None) -> TaskSpec:
    """``spec`` under the perturbation ``levels`` ({factor: level}, checked; levels 0 are
    dropped), named ``name`` or ``BASE@levels``."""
    base = spec.base or spec.name
    merged = check_levels({**spec.perturb, **levels}, FACTORS)
    if not merged:
        return get_task(base)
    return replace(spec, name=name or f"{base}{PERTURB_SEPARATOR}{levels_text(merged)}",
                   make_env=partial(_perturbed_env, spec.make_env, FrozenMapping(merged)),
                   perturb=merged, base=base,
                   tags=(*spec.tags, "perturbed",
                         *(f"perturb-{k}-{v}" for k, v in merged.items())),
                   description=f"{spec.description} (perturbed: {levels_text(merged)})")


def _perturbed_env(make_env: Callable[..., "gym.Env"], levels: Mapping[str, int], **kwargs):
    return make_env(perturb={**levels, **dict(kwargs.pop("perturb", None) or {})}, **kwargs)


def agent_names() -> list[str]:
    return sorted({ORACLE, *agents()})


def _factory(name: str) -> AgentFactory:
    table = agents()
    if name not in table:
        raise UnknownNameError(f"unknown agent {name!r}; valid agents: {', '.join(agent_names())}")
    return table[name]


def agent_description(name: str) -> str:
    """One line on what agent ``name`` is: its factory's ``description``, else the first line
    of the docstring of what the entry point names (a plain function's own, a factory's
    class's)."""
    if name == ORACLE:
        return "the task's scripted oracle"
    factory = _factory(name)
    if factory.description or isinstance(factory, FunctionFactory):
        return factory.description
    return first_doc_line(type(factory))


def check_agent_options(name: str, task: TaskSpec, options: Mapping[str, Any]) -> None:
    """Raise ValueError when agent ``name`` (on ``task``, for the oracle) does not take one of
    ``options``, naming the ones it does take."""
    if name != ORACLE:
        _factory(name).check_options(dict(options))
        return
    unknown = sorted(set(options) - set(task.oracle_options))
    if unknown:
        valid = ", ".join(task.oracle_options) or "none"
        raise ValueError(f"the oracle of {task.name!r} does not take {unknown}; its options: "
                         f"{valid}")


def set_agent_threads(name: str, n: int) -> None:
    """Tell agent ``name``'s factory to compute with ``n`` threads from now on in this process
    (``AgentFactory.set_threads``; the oracle has none to set)."""
    if name != ORACLE:
        _factory(name).set_threads(n)


def make_agent(name: str, task: TaskSpec, env: "gym.Env", seed: int,
               options: dict[str, str] | None = None) -> Agent:
    """Build agent ``name`` for ``task`` on ``env``; errors list the valid names. What the
    factory returns is always an ``Agent``: an object with ``reset`` and ``act`` that does not
    subclass it is wrapped in ``sandbox.agent.AgentAdapter`` (its hooks keep the defaults)."""
    options = dict(options or {})
    if name == ORACLE:
        if task.make_oracle is None:
            raise UnknownNameError(f"task {task.name!r} has no scripted oracle")
        check_agent_options(name, task, options)
        return as_agent(task.make_oracle(env, seed, **options))
    factory = _factory(name)
    factory.check_options(options)
    return as_agent(factory(env, seed, **options))


def agent_observation_size(name: str, task_name: str) -> Any:
    """The image size agent ``name`` asks for on ``task_name``: (h, w), None for no image, or
    ``NO_PREFERENCE`` when the agent does not say (then the task's own size is used)."""
    if name == ORACLE:
        return NO_PREFERENCE
    return _factory(name).observation_size(get_task(task_name))


def agent_observation_framing(name: str, task_name: str) -> str | None:
    """How agent ``name`` wants frames of another aspect than the camera's framed on
    ``task_name`` (``sandbox.render.FRAMINGS``), or None when it does not say."""
    if name == ORACLE:
        return None
    return _factory(name).observation_framing(get_task(task_name))


def agent_provenance(name: str, task_name: str) -> dict[str, Any] | None:
    """What agent ``name`` loads on ``task_name`` (checkpoint folders, trained steps, weight
    hashes), for the run's metadata; None when the agent has no such record."""
    if name == ORACLE:
        return None
    return _factory(name).provenance(get_task(task_name))
