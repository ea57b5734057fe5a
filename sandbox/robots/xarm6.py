"""The xArm6-style arm (assets/xarm6/xarm6.xml) with LanguageTable's cylinder pusher.

The pusher reproduces ``cylinder_real.urdf``: a 10 x 10 x 30 mm head and a tip cylinder of
radius 0.0127 m and length 0.135 m whose centre sits 0.0687 m below the link-6 flange. With the
flange held at the original EFFECTOR_HEIGHT (0.145 m) the tip spans z = 0.0088 .. 0.1438 m: a
25.4 mm pusher hanging about 9 mm above the table, taller than the blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sandbox.assets import asset_path
from sandbox.robots.robot import RobotDescription

JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
ARM_BODIES = ("link_base", "link1", "link2", "link3", "link4", "link5", "link6")
# The original's INITIAL_JOINT_POSITIONS: flange at (0.30, -0.20, 0.145), tool pointing down.
HOME_QPOS = np.array([-0.5875, 0.1599, -0.4993, 0.0017, 0.3393, -3.7250])
# EFFECTOR_DOWN_ROTATION = rotvec (0, pi, 0): flange z points down, flange x along world -x.
TOOL_DOWN_QUAT = np.array([0.0, 0.0, 1.0, 0.0])  # wxyz


@dataclass(frozen=True)
class PusherConfig:
    radius_m: float = 0.0127
    length_m: float = 0.135
    tip_center_below_flange_m: float = 0.0687
    head_center_below_flange_m: float = 0.0397
    friction: float = 0.5  # max(0.5, block 0.25) = Bullet's 1.0 x 0.5 block-tip product
    mass_kg: float = 0.1
    rgba: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 1.0)


def add_pusher(link6: mujoco.MjsBody, cfg: PusherConfig) -> None:
    """Attach the head, the colliding tip and the ``pusher_tip`` site below the flange."""
    head = link6.add_geom()
    head.name = "pusher_head"
    head.type = mujoco.mjtGeom.mjGEOM_BOX
    head.size = [0.005, 0.005, 0.015]
    head.pos = [0, 0, cfg.head_center_below_flange_m]
    head.mass = cfg.mass_kg
    head.rgba = [0.2, 0.2, 0.2, 1.0]
    head.contype = head.conaffinity = 0
    head.group = 2
    tip = link6.add_geom()
    tip.name = "pusher"
    tip.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    tip.size = [cfg.radius_m, cfg.length_m / 2, 0]
    tip.pos = [0, 0, cfg.tip_center_below_flange_m]
    tip.mass = cfg.mass_kg
    tip.friction = [cfg.friction, 0.005, 0.0001]
    tip.condim = 3
    tip.rgba = list(cfg.rgba)
    tip.contype = tip.conaffinity = 1
    tip.group = 2
    site = link6.add_site()
    site.name = "pusher_tip"
    site.pos = [0, 0, cfg.tip_center_below_flange_m + cfg.length_m / 2]
    site.size = [0.004, 0, 0]
    site.group = 5


def xarm6_spec(pusher: PusherConfig | None = PusherConfig(), gravcomp: bool = True) -> mujoco.MjSpec:
    """The arm (gravity compensation on every link) with the pusher at its flange."""
    spec = mujoco.MjSpec.from_file(str(asset_path("xarm6", "xarm6.xml")))
    if gravcomp:
        for name in ARM_BODIES:
            spec.body(name).gravcomp = 1.0
    if pusher is not None:
        add_pusher(spec.body("link6"), pusher)
    return spec


def xarm6(pusher: PusherConfig | None = PusherConfig(), gravcomp: bool = True) -> RobotDescription:
    return RobotDescription(
        name="xarm6",
        spec=xarm6_spec(pusher, gravcomp),
        ik_model=xarm6_spec(pusher, gravcomp).compile(),
        joints=JOINTS,
        effector_site="flange",
        home_qpos=HOME_QPOS.copy(),
        prefix="xarm6/",
    )
