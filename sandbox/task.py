"""The task protocol the environment runs: build a scene, reset it from an rng, judge success.

A task owns its scene contents (objects, cameras, robot) and its rules; the environment owns
the loop (seeding, stepping, rendering, termination). Tasks never touch joints: they bind a
controller from ``sandbox.control`` that turns the agent's end-effector targets into commands.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Callable, Protocol

import gymnasium as gym
import mujoco
import numpy as np


SURFACE_GEOMS = ("board", "table")

FrameHook = Callable[[], None]
"""Called by a controller during a long motion whenever a video frame is due."""


class Controller(Protocol):
    """Turns one agent action (an end-effector target) into joint commands and physics."""

    action_space: gym.spaces.Space

    def step(self, model: mujoco.MjModel, data: mujoco.MjData, action: Any,
             on_frame: FrameHook | None = None) -> None: ...


class Task(ABC):
    """One task family on one scene."""

    name: str = "task"
    control_hz: float = 10.0
    camera: str = ""  # the observation camera
    camera_size: tuple[int, int] | None = None  # its own (height, width), if it has one

    @abstractmethod
    def build(self, max_render_size: tuple[int, int]) -> mujoco.MjSpec:
        """The scene spec (robot, objects, cameras); called once per environment."""

    @abstractmethod
    def bind(self, model: mujoco.MjModel) -> Controller:
        """Resolve names to ids in the compiled model and return the controller."""

    @abstractmethod
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Sample a scene and an instruction from ``rng`` and place everything (data is fresh)."""

    @abstractmethod
    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool: ...

    @property
    @abstractmethod
    def instruction(self) -> str: ...

    @abstractmethod
    def observation(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        """Non-image observation keys (the env adds ``rgb`` and ``instruction``)."""

    @abstractmethod
    def observation_spaces(self) -> dict[str, gym.Space]: ...

    @abstractmethod
    def objects(self, model: mujoco.MjModel) -> dict[str, np.ndarray]:
        """Geom ids of each task object currently in the scene, for segmentation masks."""

    def robot_geoms(self, model: mujoco.MjModel) -> np.ndarray:
        """Geom ids of the robot (arm and tool), labelled ``ROBOT_LABEL`` in masks; the default
        uses the task's ``robot`` description when it has one."""
        robot = getattr(self, "robot", None)
        return robot.geoms(model) if robot is not None else np.zeros(0, dtype=int)

    def resizable_objects(self, model: mujoco.MjModel) -> dict[str, np.ndarray]:
        """The objects the ``block_size`` perturbation resizes, as ``objects`` gives them; the
        default: every object in play."""
        return dict(self.objects(model))

    def scene_objects(self) -> tuple[str, ...]:
        """The names of the objects this task's episodes may put on the scene, where it has a
        fixed set (LanguageTable's block set); empty where objects vary (the default)."""
        return ()

    def surface_geoms(self, model: mujoco.MjModel) -> np.ndarray:
        """Geom ids of the board or table top the objects lie on (``board_color`` shades them);
        the default finds the geoms named in ``SURFACE_GEOMS``."""
        names = [n for n in SURFACE_GEOMS
                 if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) >= 0]
        return np.array([model.geom(n).id for n in names], dtype=int)

    def floor_materials(self, model: mujoco.MjModel) -> np.ndarray:
        """Material ids of the floor (``floor_texture`` changes them); the default finds the
        material named ``floor`` (``sandbox.scene.tabletop``'s)."""
        found = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, "floor")
        return np.array([found] if found >= 0 else [], dtype=int)

    def info(self) -> dict[str, Any]:
        """JSON-serialisable facts about the current episode (targets, chosen blocks)."""
        return {}

    def goal_distance(self, model: mujoco.MjModel, data: mujoco.MjData) -> float | None:
        """How far (m) the episode is from its goal now, in the quantity the success threshold
        applies to, or None for tasks that define none (the default)."""
        return None

    def step_reward(self, model: mujoco.MjModel, data: mujoco.MjData) -> float:
        """This step's reward; sparse success by default (tasks with partial credit override)."""
        return float(self.success(model, data))

    def step_limit(self) -> int | None:
        """An episode-specific step limit (CLIPort: n_blocks + 1), or None."""
        return None

    def replica(self) -> "Task":
        """A fresh, unbound task with the same settings (for a shadow env that looks ahead)."""
        raise NotImplementedError(f"task {self.name!r} cannot make a replica of itself")
