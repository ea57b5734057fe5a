"""The random baseline: uniform actions from the env's action space, seeded."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


class RandomAgent:
    def __init__(self, action_space: gym.Space, seed: int) -> None:
        self.action_space = action_space
        self.action_space.seed(seed)

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        pass

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        return np.asarray(self.action_space.sample())


def make_random_agent(env: gym.Env, seed: int, **options: str) -> RandomAgent:
    if options:
        raise ValueError(f"the random agent takes no options, got {sorted(options)}")
    return RandomAgent(env.action_space, seed)
