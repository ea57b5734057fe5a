"""LanguageTable as a ``sandbox.task.Task``: a block set, a reward family, the xArm6 pusher.

Reset, as the original (``_reset_poses_randomly``) with documented departures:
  1. (N_CHOOSE_K) draw one block combination of the split; the other blocks are parked far
     off the table with collisions and gravity off (the original parks them at (5, 5)).
  2. Draw the effector start uniformly in the spawn region and place the arm there by IK.
  3. Draw each block's xy and yaw; footprints may not overlap (``spawn.py``; the original
     allowed overlaps and settled them for 200 steps), nor be within 0.06 m of the effector.
  4. Ask the reward for a task; on FAILURE, or if it is already solved, draw a new layout
     (fresh positions each time, unlike the original's stale list; at most 1000 tries).
Settling is 0.1 s of physics with the arm holding still.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from sandbox.control import PlanarPushController, PlanarWorkspace
from sandbox.parking import Parking
from sandbox.robots.xarm6 import TOOL_DOWN_QUAT, xarm6
from sandbox.task import Task
from tasks.language_table import board
from tasks.language_table.blocks import (
    BLOCK_HEIGHT_M, BLOCK_SETS, block_color, block_shape, footprint_polygon,
    nchoosek_combinations,
)
from tasks.language_table.rewards import REWARDS, Reward
from tasks.language_table.scene import LANGUAGE_TABLE_CAMERA, language_table_scene
from tasks.language_table.spawn import SpawnRule, sample_layout
from tasks.language_table.state import BoardState

SPLITS = ("train", "test")
MAX_LAYOUT_TRIES = 1000
SETTLE_S = 0.1
PARK_XY = (5.0, 5.0)


class LayoutError(RuntimeError):
    """No valid, unsolved layout was found for this task within the retry budget."""


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


class LanguageTableTask(Task):
    control_hz = 10.0
    camera = LANGUAGE_TABLE_CAMERA.name
    camera_size = (180, 320)  # the original's IMAGE_HEIGHT x IMAGE_WIDTH

    def __init__(self, blocks: str = "block4", task: str = "b2b", split: str = "train") -> None:
        if blocks not in BLOCK_SETS:
            raise ValueError(f"unknown block set {blocks!r}; valid: {', '.join(BLOCK_SETS)}")
        if task not in REWARDS:
            raise ValueError(f"unknown task family {task!r}; valid: {', '.join(REWARDS)}")
        if split not in SPLITS:
            raise ValueError(f"unknown split {split!r}; valid: {', '.join(SPLITS)}")
        self.block_set, self.family, self.split = blocks, task, split
        self.name = f"lt-{blocks}-{task}"
        self.scene_blocks: tuple[str, ...] = tuple(BLOCK_SETS[blocks])
        self.combinations = nchoosek_combinations(split) if blocks == "nchoosek" else None
        self.robot = xarm6()
        self.workspace = PlanarWorkspace(
            x_range=(board.X_MIN, board.X_MAX), y_range=(board.Y_MIN, board.Y_MAX),
            height_m=board.EFFECTOR_HEIGHT_M, tool_quat_wxyz=tuple(TOOL_DOWN_QUAT),
        )
        self.spawn = SpawnRule(x_range=board.SPAWN_X, y_range=board.SPAWN_Y)
        self.reward: Reward = REWARDS[task]()
        self.on_table: tuple[str, ...] = ()
        self._instruction = ""

    # -- Task protocol -----------------------------------------------------------------------
    def replica(self) -> "LanguageTableTask":
        return LanguageTableTask(blocks=self.block_set, task=self.family, split=self.split)

    def scene_objects(self) -> tuple[str, ...]:
        return self.scene_blocks

    def build(self, max_render_size: tuple[int, int]) -> mujoco.MjSpec:
        return language_table_scene(self.robot, self.scene_blocks, max_render_size)

    def bind(self, model: mujoco.MjModel) -> PlanarPushController:
        self.controller = PlanarPushController(self.robot, model, self.workspace, self.control_hz)
        self._qadr = {b: model.joint(f"block_{b}").qposadr[0] for b in self.scene_blocks}
        self._vadr = {b: model.joint(f"block_{b}").dofadr[0] for b in self.scene_blocks}
        self._body = {b: model.body(f"block_{b}").id for b in self.scene_blocks}
        self._geom = {b: model.geom(f"block_{b}").id for b in self.scene_blocks}
        self.parking = Parking(model, [f"block_{b}" for b in self.scene_blocks])
        return self.controller

    @property
    def instruction(self) -> str:
        return self._instruction

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        if self.combinations is not None:
            self.on_table = self.combinations[int(rng.integers(len(self.combinations)))]
        else:
            self.on_table = self.scene_blocks
        self._set_active(model, data)
        start = np.array([rng.uniform(*board.SPAWN_X), rng.uniform(*board.SPAWN_Y)])
        self.controller.reset(model, data, start, self.robot.home_qpos)
        footprints = {b: footprint_polygon(b) for b in self.on_table}
        for _ in range(MAX_LAYOUT_TRIES):
            layout = sample_layout(footprints, self.controller.target_xy, self.spawn, rng)
            if layout is None:
                continue
            for b, (xy, yaw) in layout.items():
                self._place(data, b, xy, yaw)
            mujoco.mj_forward(model, data)
            state = self.board_state(data)
            if self.reward.reset(state, rng):  # False on FAILURE or an already-solved start
                break
        else:
            raise LayoutError(f"{self.name}: no valid layout in {MAX_LAYOUT_TRIES} tries")
        self._instruction = self.reward.instruction
        mujoco.mj_step(model, data, int(round(SETTLE_S / model.opt.timestep)))
        mujoco.mj_forward(model, data)

    def success(self, model: mujoco.MjModel, data: mujoco.MjData) -> bool:
        return bool(self.reward.success(self.board_state(data)))

    def goal_distance(self, model: mujoco.MjModel, data: mujoco.MjData) -> float:
        return self.reward.goal_distance(self.board_state(data))

    def observation(self, model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, Any]:
        return {
            "effector_translation": self.controller.effector_xyz(data)[:2].astype(np.float32),
            "effector_target_translation": self.controller.target_xy.astype(np.float32),
            "state": self.privileged_state(data),
        }

    def observation_spaces(self) -> dict[str, gym.Space]:
        lo = np.array([board.X_MIN, board.Y_MIN], np.float32) - 0.1
        hi = np.array([board.X_MAX, board.Y_MAX], np.float32) + 0.1
        block = gym.spaces.Dict({
            "position": gym.spaces.Box(-10.0, 10.0, (3,), np.float64),  # parked blocks sit near x=5
            "yaw": gym.spaces.Box(-np.pi, np.pi, (), np.float64),
            "color": gym.spaces.Text(16),
            "shape": gym.spaces.Text(16),
            "on_table": gym.spaces.Discrete(2),
        })
        return {
            "effector_translation": gym.spaces.Box(lo, hi, dtype=np.float32),
            "effector_target_translation": gym.spaces.Box(lo, hi, dtype=np.float32),
            "state": gym.spaces.Dict({b: block for b in self.scene_blocks}),
        }

    def objects(self, model: mujoco.MjModel) -> dict[str, np.ndarray]:
        return {b: np.array([self._geom[b]]) for b in self.on_table}

    def info(self) -> dict[str, Any]:
        return {"task": self.name, "blocks_on_table": list(self.on_table), **self.reward.info()}

    # -- state -------------------------------------------------------------------------------
    def block_pose(self, data: mujoco.MjData, block: str) -> tuple[np.ndarray, float]:
        q = data.qpos[self._qadr[block]:self._qadr[block] + 7]
        w, x, y, z = q[3:]
        yaw = float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        return q[:3].copy(), yaw

    def board_state(self, data: mujoco.MjData) -> BoardState:
        xy, yaw = {}, {}
        for b in self.on_table:
            pos, yaw[b] = self.block_pose(data, b)
            xy[b] = pos[:2]
        return BoardState(
            block_xy=xy, block_yaw=yaw,
            effector_xy=self.controller.effector_xyz(data)[:2],
            effector_target_xy=self.controller.target_xy.copy(),
        )

    def privileged_state(self, data: mujoco.MjData) -> dict[str, dict[str, Any]]:
        out = {}
        for b in self.scene_blocks:
            pos, yaw = self.block_pose(data, b)
            out[b] = {"position": pos, "yaw": np.array(yaw), "color": block_color(b),
                      "shape": block_shape(b), "on_table": int(b in self.on_table)}
        return out

    # -- placement ---------------------------------------------------------------------------
    def _place(self, data: mujoco.MjData, block: str, xy: np.ndarray, yaw: float,
               z: float = 0.0) -> None:
        a, v = self._qadr[block], self._vadr[block]
        data.qpos[a:a + 3] = (xy[0], xy[1], z)
        data.qpos[a + 3:a + 7] = _yaw_quat(yaw)
        data.qvel[v:v + 6] = 0.0

    def _set_active(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Blocks not on the table float, collision-free, in a row far off the board."""
        parked = 0
        for b in self.scene_blocks:
            active = b in self.on_table
            self.parking.set_in_play(model, f"block_{b}", active)
            if not active:
                xy = np.array([PARK_XY[0] + 0.1 * parked, PARK_XY[1]])
                self._place(data, b, xy, 0.0, z=BLOCK_HEIGHT_M)
                parked += 1

