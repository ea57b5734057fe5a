"""One evaluation episode: a plain-data ``EpisodeSpec`` in, an ``EpisodeResult`` out.

The spec is the unit of work that evaluation hands to workers: it is hashable, picklable and
says everything that decides the episode (task, agent, seed, step budget), so an episode gives
the same result in any process, after any other episodes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from sandbox.faults import fault_point

if TYPE_CHECKING:
    import gymnasium as gym

    from sandbox.agent import Agent


@dataclass(frozen=True)
class EpisodeSpec:
    """What decides one episode. ``seed`` seeds ``env.reset``; the agent gets ``agent_seed``."""

    task: str
    agent: str
    seed: int
    max_steps: int
    episode: int = 0

    def __post_init__(self) -> None:
        if self.max_steps <= 0:
            raise ValueError(f"max_steps must be positive, got {self.max_steps}")
        if self.seed < 0:
            raise ValueError(f"seed must be non-negative, got {self.seed}")

    @property
    def agent_seed(self) -> int:
        """A seed for the agent derived from ``seed`` but not equal to it.

        The env's generator and gymnasium's action-space sampler both seed PCG64 the same way,
        so giving both the same integer would make a random agent's actions replay the scene's
        random draws.
        """
        return int(np.random.SeedSequence([self.seed, 1]).generate_state(1, np.uint32)[0])


@dataclass
class EpisodeResult:
    """How one episode went. ``frames`` holds the ``env.render()`` frames when recorded:
    one after reset and one after each step (``steps + 1`` in all). ``goal_distance`` is
    ``info["goal_distance"]`` (m) at the end, ``start_goal_distance`` after reset and
    ``closest_goal_distance`` its smallest value from reset on; all None for tasks whose info
    has none."""

    spec: EpisodeSpec
    instruction: str
    success: bool
    steps: int
    sum_reward: float
    max_reward: float
    wall_s: float
    frames: list[np.ndarray] | None = None
    goal_distance: float | None = None
    start_goal_distance: float | None = None
    closest_goal_distance: float | None = None
    perturbation: dict[str, Any] | None = None   # what a perturbed env drew (sandbox.perturb)

    @property
    def seed(self) -> int:
        return self.spec.seed

    def record(self) -> dict[str, Any]:
        """The deterministic part, as JSON-ready plain data (no frames, no timing)."""
        return {
            "task": self.spec.task,
            "episode": self.spec.episode,
            "seed": self.spec.seed,
            "agent_seed": self.spec.agent_seed,
            "instruction": self.instruction,
            "success": self.success,
            "steps": self.steps,
            "sum_reward": self.sum_reward,
            "max_reward": self.max_reward,
            "goal_distance": self.goal_distance,
            "start_goal_distance": self.start_goal_distance,
            "closest_goal_distance": self.closest_goal_distance,
            **({} if self.perturbation is None else {"perturbation": self.perturbation}),
        }


def instruction_text(value: Any) -> str:
    """The instruction as text: a str, bytes, or LanguageTable's zero-padded UTF-8 int array."""
    if isinstance(value, str):
        return value
    if isinstance(value, bytes):
        return value.rstrip(b"\0").decode("utf-8")
    if isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.integer):
        return bytes(int(b) for b in value.ravel() if b != 0).decode("utf-8")
    return "" if value is None else str(value)


def run_episode(spec: EpisodeSpec, env: "gym.Env", agent: "Agent",
                record_video: bool = False,
                on_step: Callable[[int], None] | None = None) -> EpisodeResult:
    """Reset ``env`` with ``spec.seed``, let ``agent`` act until terminated or truncated.

    The episode also stops after ``spec.max_steps`` steps if the env's own limit is longer.
    Success is ``info["success"]`` after the last step (after reset if no step was taken).
    With ``record_video`` the env must have ``render_mode="rgb_array"``. ``on_step(steps)``,
    if given, is called after each step (for progress; it must not touch the env).
    """
    start = time.perf_counter()
    if record_video:
        if getattr(env, "render_mode", None) != "rgb_array":
            raise ValueError("record_video needs an env built with render_mode='rgb_array'")
        if hasattr(env.unwrapped, "record_frames"):
            env.unwrapped.record_frames = True
    obs, info = env.reset(seed=spec.seed)
    instruction = instruction_text(obs.get("instruction", info.get("instruction")))
    perturbation = info.get("perturbation")
    frames: list[np.ndarray] | None = None
    if record_video:
        frames = _frames(env)
    agent.reset(obs, info)
    steps, sum_reward, max_reward = 0, 0.0, 0.0
    first = closest = info.get("goal_distance")
    terminated = truncated = False
    while not (terminated or truncated) and steps < spec.max_steps:
        action = agent.act(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        sum_reward += float(reward)
        max_reward = float(reward) if steps == 1 else max(max_reward, float(reward))
        if closest is not None:
            closest = min(closest, info["goal_distance"])
        if frames is not None:
            frames.extend(_frames(env))
        if on_step is not None:
            on_step(steps)
        fault_point("episode-step")   # a test hook (sandbox.faults); nothing without it
    final = info.get("goal_distance")
    return EpisodeResult(
        spec=spec,
        instruction=instruction,
        success=bool(info.get("success", False)),
        steps=steps,
        sum_reward=sum_reward,
        max_reward=max_reward,
        wall_s=time.perf_counter() - start,
        frames=frames,
        goal_distance=None if final is None else float(final),
        start_goal_distance=None if first is None else float(first),
        closest_goal_distance=None if closest is None else float(closest),
        perturbation=perturbation,
    )


def _frames(env: "gym.Env") -> list[np.ndarray]:
    """The frames since the last call: all the env recorded (a long motion records several),
    or one ``render()`` for envs that do not record."""
    take = getattr(env.unwrapped, "take_frames", None)
    frames = take() if take is not None else [env.render()]
    if any(f is None for f in frames):
        raise ValueError("record_video needs an env built with render_mode='rgb_array'")
    return [np.asarray(f, dtype=np.uint8).copy() for f in frames]
