"""Perturbation factors of control: noise on every action, a delay line (the action executed
is the one given steps before), and an offset of the effector target that holds for the
episode.

The target offset needs the controller's help where actions are deltas (LanguageTable's
``PlanarPushController`` adds ``target_offset`` to the target it tracks); where actions are
targets themselves (CLIPort's pick-and-place, ``position_slices``), it is added to them.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from sandbox.perturb.factor import ActionFactor, ActionFilter, FactorDoc, random_unit


class _Noise(ActionFilter):
    def __init__(self, sigma: np.ndarray, rng: np.random.Generator) -> None:
        self.sigma, self.rng = sigma, rng
        self.drawn = {"sigma": sigma.round(6).tolist()}

    def __call__(self, action: np.ndarray) -> np.ndarray:
        return action + self.rng.normal(size=action.shape) * self.sigma


class ActionNoise(ActionFactor):
    name = "action_noise"
    doc = FactorDoc("control", "Gaussian noise added to every action, as a share of the action "
                    "space's half-range per dimension (then clipped to it, as any action)",
                    ("sigma 5%", "sigma 10%", "sigma 20%"))
    SHARE = (0.0, 0.05, 0.10, 0.20)

    def start(self, level, rng, space, controller) -> ActionFilter:
        half = (np.asarray(space.high, float) - np.asarray(space.low, float)) / 2
        return _Noise(self.SHARE[level] * half, rng)


class _Delay(ActionFilter):
    def __init__(self, steps: int, idle: np.ndarray) -> None:
        self.line = deque([idle.copy() for _ in range(steps)])
        self.drawn = {"steps": steps}

    def __call__(self, action: np.ndarray) -> np.ndarray:
        self.line.append(action)
        return self.line.popleft()


class ActionLatency(ActionFactor):
    name = "action_latency"
    doc = FactorDoc("control", "a delay line: each step executes the action given that many "
                    "steps before (the first steps execute the controller's idle action)",
                    ("1 step", "2 steps", "3 steps"),
                    rules="none; the episode's step budget is unchanged")

    def applies_to(self, task, model, controller) -> str | None:
        return None if hasattr(controller, "idle_action") else (
            "its actions are whole motions (no idle action to fill the delay with)")

    def start(self, level, rng, space, controller) -> ActionFilter:
        return _Delay(level, np.asarray(controller.idle_action(), dtype=float))


class _Offset(ActionFilter):
    def __init__(self, offset: np.ndarray, controller: Any) -> None:
        self.offset, self.slices = offset, None
        self.drawn = {"offset_m": offset.round(5).tolist()}
        if hasattr(controller, "target_offset"):
            controller.target_offset = offset.copy()      # the controller tracks it
        else:
            self.slices = controller.position_slices       # targets in the action itself

    def __call__(self, action: np.ndarray) -> np.ndarray:
        if self.slices is None:
            return action
        out = action.copy()
        for s in self.slices:
            out[s] += self.offset
        return out


class TargetOffset(ActionFactor):
    name = "target_offset"
    doc = FactorDoc("control", "a constant offset of the effector target in the table's plane, "
                    "in a random direction, for the whole episode (as a miscalibrated arm)",
                    ("0.5-1 cm", "1-2 cm", "2-4 cm"))
    OFFSET_M = (0.0, 0.01, 0.02, 0.04)

    def applies_to(self, task, model, controller) -> str | None:
        if hasattr(controller, "target_offset") or hasattr(controller, "position_slices"):
            return None
        return f"the {type(controller).__name__} has no effector target to offset"

    def start(self, level, rng, space, controller) -> ActionFilter:
        offset = random_unit(rng, 2) * self.OFFSET_M[level] * rng.uniform(0.5, 1.0)
        return _Offset(offset, controller)


ACTION_FACTORS = (ActionNoise(), ActionLatency(), TargetOffset())
