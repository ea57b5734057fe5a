"""The random baseline: uniform actions from the env's action space, seeded."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from sandbox.agent import Agent, AgentFactory


class RandomAgent(Agent):
    def __init__(self, action_space: gym.Space, seed: int) -> None:
        self.action_space = action_space
        self.action_space.seed(seed)

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        pass

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        return np.asarray(self.action_space.sample())


class RandomAgentFactory(AgentFactory):
    description = "uniform random actions from the env's action space (seeded)"
    options = ()

    def __call__(self, env: gym.Env, seed: int, **options: str) -> RandomAgent:
        self.check_options(options)
        return RandomAgent(env.action_space, seed)


make_random_agent = RandomAgentFactory()
"""The ``random`` entry point: ``make_random_agent(env, seed)``."""
