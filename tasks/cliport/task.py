"""CLIPort put-block-in-bowl as a ``sandbox.task.Task``: UR5e with suction, pick-and-place steps.

The scene holds a fixed pool of objects (3 target bowls, 3 target blocks, and for each of the 6
distractor slots one block and one bowl); each reset places the episode's objects, recolours
them, and parks the rest far off the table with collisions and gravity off, so the model is
compiled once. Target bowls are fixed to the world (their pose is moved between episodes);
distractor bowls are free and graspable, as in the original.

The episode comes from ``episode.sample_episode(seed, variant, split)`` with ``seed`` drawn
from the env's generator, so ``reset(seed=s)`` is deterministic; success is every target block
within 0.05 m (xy) of a target bowl's centre, the reward is the progress gained this step
(1 / n_blocks per block, as the original), and an episode allows n_blocks + 1 steps.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from sandbox.parking import Parking
from sandbox.primitives import PickPlaceConfig, PickPlaceController
from sandbox.robots.ur5e import TOOL_DOWN_QUAT, ur5e
from sandbox.scene import BoardSpec, CameraSpec, TabletopConfig, attach_robot, tabletop
from sandbox.suction import Suction, add_suction_welds
from sandbox.task import Task
from tasks.cliport import colors
from tasks.cliport.episode import EpisodeLayout, sample_episode
from tasks.cliport.instructions import DONE
from tasks.cliport.objects import BLOCK_SIZE_M, add_block, add_bowl
from tasks.cliport.rewards import blocks_in_bowls, goal_distance

MAX_BOWLS = MAX_BLOCKS = 3
N_DISTRACTORS = 6
TIMESTEP_S = 0.002
PARK_XY = (5.0, -5.0)

# The original "front" RealSense pose (1.0, 0, 0.75), Euler (pi/4, pi, -pi/2): looking back at
# the robot 45 deg down, image right = +y. Square 336 x 336 frames use the video camera's
# vertical FOV (fx = 450 at 640 px height: 2 atan(320 / 450) = 70.8 deg).
_PITCH = math.pi / 4
FRONT_CAMERA = CameraSpec(
    name="front", pos=(1.0, 0.0, 0.75),
    xyaxes=(0.0, 1.0, 0.0, -math.cos(_PITCH), 0.0, math.sin(_PITCH)),
    fovy_deg=math.degrees(2 * math.atan(320 / 450)),
)
TOP_CAMERA = CameraSpec(name="top", pos=(0.5, 0.0, 1.0), xyaxes=(0.0, 1.0, 0.0, -1.0, 0.0, 0.0),
                        fovy_deg=60.0)
BOARD = BoardSpec(size_m=(0.5, 1.0), center_xy=(0.5, 0.0), rgba=(0.2, 0.2, 0.2, 1.0))


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


class PutBlockInBowlTask(Task):
    camera = FRONT_CAMERA.name
    control_hz = 1.0  # one pick-and-place per step; videos get their frames from the motion

    def __init__(self, variant: str = "seen", split: str = "train",
                 place_yaw: bool = False) -> None:
        """``place_yaw`` adds a 7th action value: the tool's yaw for the place."""
        if variant not in colors.VARIANTS:
            raise ValueError(f"unknown variant {variant!r}; valid: {', '.join(colors.VARIANTS)}")
        if split not in colors.SPLITS:
            raise ValueError(f"unknown split {split!r}; valid: {', '.join(colors.SPLITS)}")
        self.variant, self.split, self.place_yaw = variant, split, place_yaw
        self.name = f"cliport-{variant}-{split}"
        self.robot = ur5e()
        self.target_bowls = tuple(f"bowl_target_{i}" for i in range(MAX_BOWLS))
        self.target_blocks = tuple(f"block_target_{i}" for i in range(MAX_BLOCKS))
        self.distractor_blocks = tuple(f"block_distractor_{i}" for i in range(N_DISTRACTORS))
        self.distractor_bowls = tuple(f"bowl_distractor_{i}" for i in range(N_DISTRACTORS))
        self.free_objects = self.target_blocks + self.distractor_blocks + self.distractor_bowls
        self.layout: EpisodeLayout | None = None
        self.active: tuple[str, ...] = ()
        self._progress = 0.0
        self._instruction = ""

    # -- Task protocol -----------------------------------------------------------------------
    def replica(self) -> "PutBlockInBowlTask":
        return PutBlockInBowlTask(self.variant, self.split, self.place_yaw)

    def build(self, max_render_size: tuple[int, int]) -> mujoco.MjSpec:
        spec = tabletop(TabletopConfig(
            timestep_s=TIMESTEP_S, floor_friction=1.0, board=BOARD,
            cameras=(FRONT_CAMERA, TOP_CAMERA), max_render_size=max_render_size,
            floor_rgb=((0.82, 0.82, 0.82), (0.78, 0.78, 0.78)),  # the original shows no floor
        ))
        grey = (0.5, 0.5, 0.5, 1.0)
        for name in self.target_bowls:
            add_bowl(spec, name, grey, fixed=True)
        for name in self.distractor_bowls:
            add_bowl(spec, name, grey, fixed=False)
        for name in self.target_blocks + self.distractor_blocks:
            add_block(spec, name, grey)
        attach_robot(spec, self.robot)
        add_suction_welds(spec, self.robot.scene_name("suction_cup"), self.free_objects)
        return spec

    def bind(self, model: mujoco.MjModel) -> PickPlaceController:
        self.suction = Suction(model, self.robot.scene_name("suction_cup"),
                               self.robot.scene_name("suction_cup"), self.free_objects)
        self.controller = PickPlaceController(
            self.robot, model, self.suction, TOOL_DOWN_QUAT, list(self.free_objects),
            PickPlaceConfig(place_yaw=self.place_yaw),
        )
        self.parking = Parking(model, self.target_bowls + self.free_objects)
        self._body, self._geoms = self.parking.body, self.parking.geoms
        self._qadr = {n: model.joint(n).qposadr[0] for n in self.free_objects}
        self._vadr = {n: model.joint(n).dofadr[0] for n in self.free_objects}
        return self.controller

    @property
    def instruction(self) -> str:
        return self._instruction

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        layout = sample_episode(int(rng.integers(0, 2**31 - 1)), self.variant, self.split)
        self.layout = layout
        placed: dict[str, tuple[str, tuple, float]] = {}
        for name, xy, yaw in layout.target_bowls:
            placed[name] = (layout.bowl_color, xy, yaw)
        for name, xy, yaw in layout.target_blocks:
            placed[name] = (layout.block_color, xy, yaw)
        for _kind, name, color, xy, yaw in layout.distractors:
            placed[name] = (color, xy, yaw)
        self.active = tuple(placed)
        parked = 0
        for name in self.target_bowls + self.free_objects:
            on = name in placed
            self.parking.set_in_play(model, name, on)
            if on:
                color, xy, yaw = placed[name]
                model.geom_rgba[self._geoms[name], :3] = colors.COLORS[color]
                self._pose(model, data, name, xy, yaw)
            else:
                self._pose(model, data, name, (PARK_XY[0] + 0.2 * parked, PARK_XY[1]), 0.0,
                           z=0.5)
                parked += 1
        self.controller.reset(model, data)
        mujoco.mj_forward(model, data)
        self._progress = self.progress(data)
        self._instruction = layout.instruction

    def _pose(self, model, data, name: str, xy, yaw: float, z: float | None = None) -> None:
        if name in self._qadr:
            a, v = self._qadr[name], self._vadr[name]
            height = BLOCK_SIZE_M / 2 if name.startswith("block") else 0.0
            data.qpos[a:a + 3] = (xy[0], xy[1], height if z is None else z)
            data.qpos[a + 3:a + 7] = _yaw_quat(yaw)
            data.qvel[v:v + 6] = 0.0
        else:  # a fixed target bowl: move the body itself
            b = self._body[name]
            model.body_pos[b] = (xy[0], xy[1], 0.0 if z is None else z)
            model.body_quat[b] = _yaw_quat(yaw)

    # -- state and success -------------------------------------------------------------------
    def xy(self, data: mujoco.MjData, name: str) -> np.ndarray:
        return data.xpos[self._body[name]][:2].copy()

    def _in_bowls(self, data: mujoco.MjData) -> dict[str, bool]:
        assert self.layout is not None
        blocks = {n: self.xy(data, n) for n, _, _ in self.layout.target_blocks}
        bowls = {n: self.xy(data, n) for n, _, _ in self.layout.target_bowls}
        return blocks_in_bowls(blocks, bowls)

    def goal_distance(self, model: mujoco.MjModel, data: mujoco.MjData) -> float | None:
        if self.layout is None:
            return None
        return goal_distance(
            {n: self.xy(data, n) for n, _, _ in self.layout.target_blocks},
            {n: self.xy(data, n) for n, _, _ in self.layout.target_bowls})

    def progress(self, data: mujoco.MjData) -> float:
        inside = self._in_bowls(data)
        return sum(inside.values()) / len(inside)

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return all(self._in_bowls(data).values())

    def step_reward(self, model: mujoco.MjModel, data: mujoco.MjData) -> float:
        now = self.progress(data)
        gained, self._progress = now - self._progress, now
        if now >= 1.0 - 1e-9:
            self._instruction = DONE
        return gained

    def step_limit(self) -> int | None:
        return None if self.layout is None else self.layout.max_steps

    def observation(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        return {
            "effector_translation": self.controller.effector_xyz(data).astype(np.float32),
            "state": self.privileged_state(data),
        }

    def observation_spaces(self) -> dict[str, gym.Space]:
        obj = gym.spaces.Dict({
            "position": gym.spaces.Box(-10.0, 10.0, (3,), np.float64),
            "yaw": gym.spaces.Box(-np.pi, np.pi, (), np.float64),
            "color": gym.spaces.Text(16, min_length=0),  # "" for parked objects
            "kind": gym.spaces.Text(8),
            "role": gym.spaces.Text(16),
            "on_table": gym.spaces.Discrete(2),
        })
        names = self.target_bowls + self.free_objects
        return {
            "effector_translation": gym.spaces.Box(-2.0, 2.0, (3,), np.float32),
            "state": gym.spaces.Dict({n: obj for n in names}),
        }

    def privileged_state(self, data: mujoco.MjData) -> dict[str, dict[str, Any]]:
        colour = {}
        if self.layout is not None:
            colour = {n: self.layout.bowl_color for n, _, _ in self.layout.target_bowls}
            colour |= {n: self.layout.block_color for n, _, _ in self.layout.target_blocks}
            colour |= {name: c for _k, name, c, _xy, _yaw in self.layout.distractors}
        out = {}
        for name in self.target_bowls + self.free_objects:
            b = self._body[name]
            w, x, y, z = data.xquat[b]
            out[name] = {
                "position": data.xpos[b].copy(),
                "yaw": np.array(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))),
                "color": colour.get(name, ""),
                "kind": "bowl" if name.startswith("bowl") else "block",
                "role": "target" if "target" in name else "distractor",
                "on_table": int(name in self.active),
            }
        return out

    def objects(self, model: mujoco.MjModel) -> dict[str, np.ndarray]:
        return {n: self._geoms[n] for n in self.active}

    def resizable_objects(self, model: mujoco.MjModel) -> dict[str, np.ndarray]:
        """The blocks: a bowl keeps its size (``block_size`` is about what is picked)."""
        return {n: g for n, g in self.objects(model).items() if n.startswith("block")}

    def info(self) -> dict[str, Any]:
        if self.layout is None:
            return {"task": self.name}
        last = self.controller.last
        return {
            "task": self.name, "variant": self.variant, "split": self.split,
            "n_blocks": self.layout.n_blocks, "n_bowls": self.layout.n_bowls,
            "block_color": self.layout.block_color, "bowl_color": self.layout.bowl_color,
            "progress": self._progress, "max_steps": self.layout.max_steps,
            "grasped": last.grasped, "placed": last.placed,
        }
