"""Compose a tabletop scene with ``mujoco.MjSpec``: floor, optional board, light, cameras, arm.

Pieces compose like dm_control's composer: each adds itself to a parent spec. Observation
rendering wants no shadows and no multisampling on llvmpipe, so the scene sets
``offsamples=0`` and every light it adds has ``castshadow=False``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from sandbox.robots.robot import RobotDescription


@dataclass(frozen=True)
class CameraSpec:
    """A fixed camera: position, image-right (x) and image-up (y) axes in world, vertical FOV."""

    name: str
    pos: tuple[float, float, float]
    xyaxes: tuple[float, float, float, float, float, float]
    fovy_deg: float


@dataclass(frozen=True)
class BoardSpec:
    """A flat visual-only board lying on the floor (the LanguageTable board has no collision)."""

    size_m: tuple[float, float]
    center_xy: tuple[float, float]
    rgba: tuple[float, float, float, float]
    thickness_m: float = 0.0004


@dataclass(frozen=True)
class TabletopConfig:
    timestep_s: float = 0.002
    floor_friction: float = 0.5
    floor_size_m: float = 3.0
    board: BoardSpec | None = None
    cameras: tuple[CameraSpec, ...] = field(default_factory=tuple)
    max_render_size: tuple[int, int] = (640, 640)  # (height, width) of the offscreen buffer
    render_slices: int = 16
    render_stacks: int = 8
    floor_rgb: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.15, 0.2, 0.6), (0.9, 0.9, 0.9))  # checker colours (PyBullet's plane look)


def tabletop(cfg: TabletopConfig) -> mujoco.MjSpec:
    """A world with a checkered collision floor at z=0, a board, a light and cameras."""
    spec = mujoco.MjSpec()
    spec.modelname = "tabletop"
    spec.option.timestep = cfg.timestep_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.quality.offsamples = 0
    # Coarser tessellation of capsules/cylinders: a third less rendering time on llvmpipe at
    # observation sizes, with no visible faceting at 320 x 180.
    spec.visual.quality.numslices = cfg.render_slices
    spec.visual.quality.numstacks = cfg.render_stacks
    spec.visual.global_.offheight = int(cfg.max_render_size[0])
    spec.visual.global_.offwidth = int(cfg.max_render_size[1])
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]

    tex = spec.add_texture()
    tex.name = "floor_checker"
    tex.type = mujoco.mjtTexture.mjTEXTURE_2D
    tex.builtin = mujoco.mjtBuiltin.mjBUILTIN_CHECKER
    tex.rgb1 = list(cfg.floor_rgb[0])
    tex.rgb2 = list(cfg.floor_rgb[1])
    tex.width = tex.height = 512
    mat = spec.add_material()
    mat.name = "floor"
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_checker"
    mat.texrepeat = [cfg.floor_size_m * 2, cfg.floor_size_m * 2]

    floor = spec.worldbody.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [cfg.floor_size_m, cfg.floor_size_m, 0.1]
    floor.material = "floor"
    floor.friction = [cfg.floor_friction, 0.005, 0.0001]
    floor.condim = 3

    if cfg.board is not None:
        add_board(spec, cfg.board)

    light = spec.worldbody.add_light()
    light.name = "top_light"
    light.pos = [0.35, 0.0, 2.0]
    light.dir = [0.0, 0.0, -1.0]
    light.castshadow = False
    light.diffuse = [0.5, 0.5, 0.5]

    for cam in cfg.cameras:
        add_camera(spec, cam)
    return spec


def add_board(spec: mujoco.MjSpec, board: BoardSpec) -> None:
    geom = spec.worldbody.add_geom()
    geom.name = "board"
    geom.type = mujoco.mjtGeom.mjGEOM_BOX
    geom.size = [board.size_m[0] / 2, board.size_m[1] / 2, board.thickness_m / 2]
    geom.pos = [board.center_xy[0], board.center_xy[1], board.thickness_m / 2]
    geom.rgba = list(board.rgba)
    geom.contype = geom.conaffinity = 0


def add_camera(spec: mujoco.MjSpec, cam: CameraSpec) -> None:
    c = spec.worldbody.add_camera()
    c.name = cam.name
    c.pos = list(cam.pos)
    c.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    c.alt.xyaxes = list(cam.xyaxes)
    c.fovy = cam.fovy_deg


def attach_robot(spec: mujoco.MjSpec, robot: RobotDescription, pos=(0.0, 0.0, 0.0)) -> None:
    """Attach the arm's base body at ``pos`` (its lights and options stay behind)."""
    frame = spec.worldbody.add_frame()
    frame.pos = list(pos)
    frame.attach_body(robot.spec.body(robot.spec.worldbody.first_body().name), robot.prefix, "")


def look_at_xyaxes(pos, target, up=(0.0, 0.0, 1.0)) -> tuple[float, ...]:
    """``xyaxes`` for a camera at ``pos`` looking at ``target`` with world ``up`` kept upward."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    return (*right, *cam_up)
