"""The agent protocol: what the evaluator calls on an agent and on the factory that builds it.

An ``Agent`` sees an observation and answers with an action; its optional hooks (``settings``,
``timings``, ``video_frames``, ``close``) have defaults that do nothing, so the evaluator
always calls them and never asks whether an agent has them. An ``AgentFactory`` builds agents
(``factory(env, seed, **options)``), names the options it takes (so a wrong
``--agent-option`` is refused before any episode runs) and answers per-task questions
(``observation_size``, ``observation_framing``, ``provenance``) with defaults that say nothing;
``set_threads`` fixes how many threads its agents compute with (nothing by default).

Third-party agents plug in the old way too: the registry wraps a plain function registered as
an agent entry point in a ``FunctionFactory`` (it takes any option and answers every question
with the default), and an agent object with ``reset`` and ``act`` that is not an ``Agent`` in
an ``AgentAdapter`` (which forwards those two and keeps the defaults of the hooks).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, Callable, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    import gymnasium as gym

    from sandbox.registry import TaskSpec


class _NoPreference:
    """The type of ``NO_PREFERENCE``: an agent that leaves the image size to the task."""

    _instance: "_NoPreference | None" = None

    def __new__(cls) -> "_NoPreference":   # one instance, also after unpickling
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __reduce__(self):
        return (_NoPreference, ())

    def __repr__(self) -> str:
        return "NO_PREFERENCE"


NO_PREFERENCE = _NoPreference()
"""``AgentFactory.observation_size``'s answer when the agent leaves the size to the task."""


class Agent(ABC):
    """Everything an agent does: see an observation, answer with an action (an end-effector
    target); the hooks below have defaults, override those the agent has something to say in."""

    @abstractmethod
    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        """A new episode starts from ``obs``."""

    @abstractmethod
    def act(self, obs: dict[str, Any]) -> np.ndarray:
        """The action for ``obs``."""

    def settings(self) -> dict[str, Any] | None:
        """The options the agent runs with, its defaults resolved, for the run's record; None
        when it has none to report."""
        return None

    def timings(self) -> dict[str, float]:
        """Wall seconds spent per stage of the agent (e.g. encode, sample, idm) so far."""
        return {}

    def video_frames(self, frames: list[np.ndarray]) -> list[np.ndarray]:
        """The episode's video frames as the agent wants them shown (e.g. with its slot masks
        beside them); unchanged by default."""
        return frames

    def close(self) -> None:
        """Release what the agent holds (e.g. a shadow env); nothing by default."""


class AgentFactory(ABC):
    """Builds an agent for an env: ``factory(env, seed, **options)``. ``options`` are the user's
    ``--agent-option KEY=VALUE`` strings; ``check_options`` refuses names not in ``options``."""

    description: str = ""
    options: tuple[str, ...] = ()

    @abstractmethod
    def __call__(self, env: "gym.Env", seed: int, **options: str) -> Agent:
        """An agent for ``env`` (already built, so its action space is known)."""

    def check_options(self, options: dict[str, Any]) -> None:
        """Raise ValueError naming the options this factory does not take and those it does."""
        unknown = sorted(set(options) - set(self.options))
        if unknown:
            valid = ", ".join(self.options) or "none"
            raise ValueError(f"unknown agent options {unknown}; valid: {valid}")

    def observation_size(self, task: "TaskSpec") -> tuple[int, int] | None | _NoPreference:
        """The camera size (h, w) the agent needs on ``task``, None for no image, or
        ``NO_PREFERENCE`` to leave it to the task (the default)."""
        return NO_PREFERENCE

    def observation_framing(self, task: "TaskSpec") -> str | None:
        """How frames of another aspect than the camera's should be framed for the agent on
        ``task`` (``sandbox.render.FRAMINGS``), or None when it does not say (the default)."""
        return None

    def provenance(self, task: "TaskSpec") -> dict[str, Any] | None:
        """What the agent loads on ``task`` (checkpoint folders, trained steps, weight
        hashes) for the run's metadata; None without such a record (the default)."""
        return None

    def set_threads(self, n: int) -> None:
        """Compute with ``n`` threads (e.g. ``torch.set_num_threads``) in this process: the
        evaluator calls it before building each episode's agent, with the same ``n`` in one
        process and in its workers, so the worker count cannot change the arithmetic. Nothing
        by default (an agent without a thread pool)."""


class FunctionFactory(AgentFactory):
    """A plain ``function(env, seed, **options)`` as a factory: it takes any option (the
    function checks its own) and answers every per-task question with the default."""

    def __init__(self, function: Callable[..., Any], description: str = "") -> None:
        self.function = function
        self.description = description or first_doc_line(function)

    def __call__(self, env: "gym.Env", seed: int, **options: str) -> Agent:
        return as_agent(self.function(env, seed, **options))

    def check_options(self, options: dict[str, Any]) -> None:
        """Any option: the function is the only judge of what it takes."""


@runtime_checkable
class _ResetAct(Protocol):
    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None: ...

    def act(self, obs: dict[str, Any]) -> np.ndarray: ...


class AgentAdapter(Agent):
    """An object with ``reset`` and ``act`` that does not subclass ``Agent``: those two are
    forwarded; the hooks keep their defaults (subclass ``Agent`` to report settings, timings,
    video frames or to be closed)."""

    def __init__(self, inner: _ResetAct) -> None:
        self.inner = inner

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        self.inner.reset(obs, info)

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        return self.inner.act(obs)


def as_agent(obj: Any) -> Agent:
    """``obj`` itself if it is an ``Agent``, else wrapped once in an ``AgentAdapter``."""
    if isinstance(obj, Agent):
        return obj
    if not isinstance(obj, _ResetAct):
        raise TypeError(f"an agent needs reset(obs, info) and act(obs); got {type(obj).__name__}")
    return AgentAdapter(obj)


def first_doc_line(obj: Any) -> str:
    """The first non-empty line of ``obj``'s docstring ('' without one)."""
    lines = [line.strip() for line in (obj.__doc__ or "").splitlines()]
    return next((line for line in lines if line), "")
