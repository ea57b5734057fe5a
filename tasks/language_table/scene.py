"""The LanguageTable scene: floor, dark board, xArm6 with pusher, blocks, two cameras.

The ``language_table`` camera reproduces the original's pose and intrinsics: position
(0.75, 0, 0.5), looking back at the robot 54 deg below horizontal, image right = +y world,
fx = fy = 0.803 x 320 = 256.96 px for a 320 x 180 image, i.e. a vertical FOV of 38.63 deg.
``top`` looks straight down at the board centre with the robot at the image top.
"""

from __future__ import annotations

import math
from typing import Sequence

import mujoco

from sandbox.robots.robot import RobotDescription
from sandbox.scene import BoardSpec, CameraSpec, TabletopConfig, attach_robot, tabletop
from tasks.language_table import board
from tasks.language_table.blocks import add_blocks

_PITCH = math.pi / 5  # the original's CAMERA_ORIENTATION Euler x
LANGUAGE_TABLE_CAMERA = CameraSpec(
    name="language_table",
    pos=(0.75, 0.0, 0.5),
    xyaxes=(0.0, 1.0, 0.0, -math.cos(_PITCH), 0.0, math.sin(_PITCH)),
    fovy_deg=math.degrees(2 * math.atan(90.0 / (0.803 * 320))),
)
TOP_CAMERA = CameraSpec(
    name="top",
    pos=(board.BOARD_CENTER_XY[0], board.BOARD_CENTER_XY[1], 0.9),
    xyaxes=(0.0, 1.0, 0.0, -1.0, 0.0, 0.0),
    fovy_deg=45.0,
)
TIMESTEP_S = 0.004  # 25 substeps per 10 Hz control step (the original: 24 x 1/240 s)


def language_table_scene(robot: RobotDescription, blocks: Sequence[str],
                         max_render_size: tuple[int, int] = (640, 640)) -> mujoco.MjSpec:
    cfg = TabletopConfig(
        timestep_s=TIMESTEP_S,
        floor_friction=0.5,
        board=BoardSpec(board.BOARD_SIZE_M, board.BOARD_CENTER_XY, board.BOARD_RGBA),
        cameras=(LANGUAGE_TABLE_CAMERA, TOP_CAMERA),
        max_render_size=max_render_size,
    )
    spec = tabletop(cfg)
    attach_robot(spec, robot)
    add_blocks(spec, blocks)
    return spec
