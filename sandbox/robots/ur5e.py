"""The UR5e-style arm (assets/ur5e/ur5e.xml) with CLIPort's suction tool, for put-block-in-bowl.

Placement. CLIPort stands a UR5 at the world origin with its base turned 180 deg, so that the
arm reaches +x. Our model's base body is the DH base frame (the ROS ``base_link`` turned 180
deg); the UR5's own DH parameters put CLIPort's homej tool tip (0.12 m past the flange) at
(0.4869, 0.1092, 0.3119), CLIPort's measured (0.487, 0.109, 0.312) to 0.3 mm, which checks
that frame. The UR5e's links differ from the UR5's, so the same joints put its tip elsewhere:

* base yaw 0: tip (0.4919, 0.1333, 0.3679), 2.5 cm off in xy;
* base yaw BASE_YAW_RAD = -2.546 deg (the quat on ``base`` in ur5e.xml): tip
  (0.4973, 0.1113, 0.3679), 1.06 cm off in xy (the UR5e's reach at homej is 1.06 cm longer).
* z stays 5.6 cm above CLIPort's: at homej the tip is at d1 + |a2| - d6 - 0.12, and the UR5e's
  shoulder (d1 = 0.1625) is 7.3 cm higher than the UR5's (0.0892) while d6 is 1.7 cm longer. A
  base yaw cannot change that; attaching the arm at z = -0.056 would (it only moves home, the
  primitive's contact-driven descent decides the real heights).

Measured (tests/sandbox/test_ur5e.py, dt = 0.002 s, gravcomp on). mink IK with the tool down
over CLIPort's workspace (x 0.25..0.75, y -0.5..0.5; z 0.02..0.1 everywhere, z up to 0.35 where
the xy radius is <= 0.80 m): mean 0.43 / max 2.6 mm with IKConfig's default posture cost 1e-2
(the pull toward homej), < 0.03 mm with 1e-3. Out of reach with the tool down: (0.75, +-0.5)
above z ~ 0.14 (0.90 m out), e.g. a CLIPort prepick there at z 0.35 ends 69 mm short. Servos
(kp 20000 / 4000, dampratio 1): a held pose drifts < 0.2 mm; a 0.1 m/s path with one IK solve
per 20 Hz step, ramped, lags 2.4 mm mean / 2.9 mm max (about speed x kv/kp; 7 mm at 0.3 m/s).

The tool points straight down at home (flange z = world -z) and its frame then equals CLIPort's
``tool_tip`` frame (rpy (pi, 0, -pi/2), CLIPort's identity action quat) turned by the base yaw;
TOOL_DOWN_QUAT is CLIPort's frame without the yaw.

The suction tool reproduces CLIPort's layout at a usable size: a visual suction base at the
flange, a visual tube, and a colliding cup cylinder (radius 1 cm; CLIPort's tip is 1 mm) whose
bottom face is the site ``suction_tip`` 0.12 m past the flange, where CLIPort's IK link
``tool_tip`` is. Suction itself is sandbox.suction (a runtime weld on the ``suction_cup`` body).

If ``SANDBOX_UR5E_MENAGERIE`` names a folder with a mujoco_menagerie ``ur5e.xml`` (and its
meshes), that model is used instead: its base gets the same placement, its arm geoms are made
visual only like ours, its actuators are replaced by this project's position servos (the
menagerie's kv/kp = 0.2 s lags ~2 cm at 0.1 m/s), the tool goes on its ``attachment_site``, and
the joints are the menagerie's ``*_joint`` names. Its tool-tip FK then matches ours to 1.2 mm
(its link offsets are rounded, e.g. a shoulder at 0.163) with the same orientation.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from sandbox.assets import asset_path
from sandbox.robots.robot import RobotDescription

MENAGERIE_ENV = "SANDBOX_UR5E_MENAGERIE"
JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
MENAGERIE_JOINTS = tuple(f"{j}_joint" for j in JOINTS)
# Both models name their bodies alike.
ARM_BODIES = ("base", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
              "wrist_2_link", "wrist_3_link")
CUP_BODY = "suction_cup"
CUP_GEOM = "suction_cup"
TIP_SITE = "suction_tip"
# CLIPort's homej.
HOME_QPOS = np.array([-1.0, -0.5, 0.5, -0.5, -0.5, 0.0]) * np.pi
BASE_YAW_RAD = -0.044444
BASE_QUAT = np.array([np.cos(BASE_YAW_RAD / 2), 0.0, 0.0, np.sin(BASE_YAW_RAD / 2)])  # wxyz
# Flange z down, flange x along world -y, y along -x: CLIPort's tool_tip frame at home (wxyz).
TOOL_DOWN_QUAT = np.array([0.0, np.sqrt(0.5), -np.sqrt(0.5), 0.0])
# The servos of ur5e.xml, reused for the menagerie model: (kp, force limit) per joint.
SERVOS = ((20000.0, 330.0),) * 3 + ((4000.0, 56.0),) * 3


@dataclass(frozen=True)
class SuctionConfig:
    length_m: float = 0.12  # flange to the cup's bottom face (CLIPort: tool0 to tool_tip)
    cup_radius_m: float = 0.01
    cup_height_m: float = 0.02
    cup_friction: float = 1.0
    cup_mass_kg: float = 0.02
    base_radius_m: float = 0.025  # visual suction base at the flange
    base_height_m: float = 0.02
    tube_radius_m: float = 0.006
    tool_mass_kg: float = 0.08  # base + tube
    rgba: tuple[float, float, float, float] = (0.35, 0.35, 0.38, 1.0)
    cup_rgba: tuple[float, float, float, float] = (0.1, 0.1, 0.1, 1.0)


def _visual_cylinder(body: mujoco.MjsBody, name: str, radius: float, z0: float, z1: float,
                     mass: float, rgba) -> None:
    g = body.add_geom()
    g.name = name
    g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    g.size = [radius, (z1 - z0) / 2, 0]
    g.pos = [0, 0, (z0 + z1) / 2]
    g.mass = mass
    g.rgba = list(rgba)
    g.contype = g.conaffinity = 0
    g.group = 2


def add_suction(parent: mujoco.MjsBody, flange_pos, flange_quat, cfg: SuctionConfig) -> None:
    """The ``suction_cup`` body at the flange frame: z out of the flange, tip at ``length_m``."""
    cup = parent.add_body()
    cup.name = CUP_BODY
    cup.pos = list(flange_pos)
    cup.quat = list(flange_quat)
    tube_top = cfg.base_height_m
    tube_bottom = cfg.length_m - cfg.cup_height_m
    tube_len = tube_bottom - tube_top
    base_mass = cfg.tool_mass_kg * cfg.base_height_m / (cfg.base_height_m + tube_len)
    _visual_cylinder(cup, "suction_base", cfg.base_radius_m, 0.0, tube_top, base_mass, cfg.rgba)
    _visual_cylinder(cup, "suction_tube", cfg.tube_radius_m, tube_top, tube_bottom,
                     cfg.tool_mass_kg - base_mass, cfg.rgba)
    g = cup.add_geom()
    g.name = CUP_GEOM
    g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
    g.size = [cfg.cup_radius_m, cfg.cup_height_m / 2, 0]
    g.pos = [0, 0, cfg.length_m - cfg.cup_height_m / 2]
    g.mass = cfg.cup_mass_kg
    g.friction = [cfg.cup_friction, 0.005, 0.0001]
    g.condim = 3
    g.rgba = list(cfg.cup_rgba)
    g.contype, g.conaffinity = 1, 3  # bit 2: objects' secondary geoms (e.g. bowl walls)
    g.group = 2
    tip = cup.add_site()
    tip.name = TIP_SITE
    tip.pos = [0, 0, cfg.length_m]
    tip.size = [0.004, 0, 0]
    tip.group = 5


def _menagerie_spec(folder: Path) -> mujoco.MjSpec:
    xml = folder / "ur5e.xml"
    if not xml.is_file():
        raise FileNotFoundError(f"{MENAGERIE_ENV}={folder} has no ur5e.xml")
    spec = mujoco.MjSpec.from_file(str(xml))
    for geom in spec.geoms:  # only the tool touches the world, as in ur5e.xml
        geom.contype = geom.conaffinity = 0
    for act in list(spec.actuators):
        spec.delete(act)
    for joint, (kp, force) in zip(MENAGERIE_JOINTS, SERVOS):
        act = spec.add_actuator()
        act.name = joint  # ArmBinding finds actuators by joint name
        act.target = joint
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=kp, dampratio=1.0, inheritrange=True)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-force, force]
    for key in list(spec.keys):
        spec.delete(key)
    return spec


def ur5e_spec(suction: SuctionConfig = SuctionConfig(), gravcomp: bool = True,
              menagerie: Path | None = None) -> mujoco.MjSpec:
    """The arm at CLIPort's placement with the suction tool on its flange."""
    if menagerie is None:
        spec = mujoco.MjSpec.from_file(str(asset_path("ur5e", "ur5e.xml")))
        flange = spec.site("flange")
    else:
        spec = _menagerie_spec(menagerie)
        # The menagerie's base body is the DH base turned 180 deg (it ships quat 0 0 0 -1).
        yaw = np.pi + BASE_YAW_RAD
        spec.body("base").quat = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
        flange = spec.site("attachment_site")
    add_suction(spec.body("wrist_3_link"), flange.pos, flange.quat, suction)
    if gravcomp:
        for name in (*ARM_BODIES, CUP_BODY):
            spec.body(name).gravcomp = 1.0
    return spec


def menagerie_folder() -> Path | None:
    folder = os.environ.get(MENAGERIE_ENV)
    return Path(folder) if folder else None


def ur5e(suction: SuctionConfig = SuctionConfig(), gravcomp: bool = True) -> RobotDescription:
    """The UR5e + suction, effector ``suction_tip``; from menagerie if SANDBOX_UR5E_MENAGERIE."""
    folder = menagerie_folder()
    return RobotDescription(
        name="ur5e",
        spec=ur5e_spec(suction, gravcomp, folder),
        ik_model=ur5e_spec(suction, gravcomp, folder).compile(),
        joints=JOINTS if folder is None else MENAGERIE_JOINTS,
        effector_site=TIP_SITE,
        home_qpos=HOME_QPOS.copy(),
        prefix="ur5e/",
    )
