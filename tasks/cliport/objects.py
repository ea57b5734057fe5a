"""Block and bowl bodies for put-block-in-bowl, built straight into an ``mujoco.MjSpec``.

Block (``stacking/block.urdf``): a 4 cm cube, 0.01 kg, friction 1.0; MuJoCo computes the
inertia from the box (the URDF's diag(1) is never used by PyBullet either, quirk 17).

Bowl: the original collides with a 14-part VHACD decomposition of a scaled mesh (quirk 18);
we build the same outside size from convex pieces instead: a floor plate plus a ring of
``BOWL_N_WALLS`` boxes, each tilted outward by ``BOWL_WALL_TILT_RAD`` so the bowl flares like
the original. Adjacent walls overlap (geoms of one body never collide with each other), so
the inside has no gaps at any height. The floor plate is an octagon made of 4 overlapping
boxes (planks turned by 45 degrees); its edges and corners lie inside the walls, so it looks
round. Every piece is a box: a block gets proper multi-point box-box contacts, where a
cylinder floor gives one point per step to a block edge and a block leaning on the wall
rocks between its two corners instead of coming to rest.

Target point (quirk 1): our bowl is centred on its body origin, which sits at the centre of
the bowl's underside (z = 0 on the table). The scoring target point is that origin's xy, i.e.
the visual centre. The original scores against its link origin, which lies ~2.7 cm from the
visual centre near the floor edge (the mesh is offset by (-2.54, +0.88) cm); centring makes
the task slightly more forgiving, since any block resting on the floor is within 5 cm.

Contacts: the bowl's geoms have ``priority`` 1, so every bowl contact uses the bowl's own
friction (1.0), condim (3) and a stiffer solver setting (``BOWL_SOLREF`` / ``BOWL_SOLIMP``).
MuJoCo's soft contacts are mass-normalised, so with the default solref (0.02) a 10 g block
pressed with a few newtons sinks several millimetres into a 1 cm wall, and once past half
the wall the box-box contact normal flips and the block tunnels out. With these settings a
20 N push penetrates < 1 mm. (MuJoCo clamps the 0.004 s time constant to 2 timesteps if the
timestep is larger than 0.002 s.)

Naming: a block is body, free joint and geom ``name``; a bowl is body ``name``, free joint
``name`` (movable bowls only) and geoms ``name/floor_0`` .. ``name/floor_3``, ``name/wall_00``
.. ``name/wall_15``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

__all__ = [
    "BLOCK_FRICTION",
    "BLOCK_MASS_KG",
    "BLOCK_SIZE_M",
    "BOWL_FLOOR_M",
    "BOWL_FLOOR_TOP_M",
    "BOWL_FRICTION",
    "BOWL_HEIGHT_M",
    "BOWL_INNER_FLOOR_RADIUS_M",
    "BOWL_INNER_RIM_RADIUS_M",
    "BOWL_MASS_KG",
    "BOWL_N_WALLS",
    "BOWL_RADIUS_M",
    "BOWL_SOLIMP",
    "BOWL_SOLREF",
    "BOWL_WALL_THICKNESS_M",
    "BOWL_WALL_TILT_RAD",
    "add_block",
    "add_bowl",
    "yaw_quat",
]

BLOCK_SIZE_M = 0.04
BLOCK_MASS_KG = 0.01
BLOCK_FRICTION = 1.0

BOWL_MASS_KG = 0.1
BOWL_FRICTION = 1.0
BOWL_HEIGHT_M = 0.036  # rim top (the original's measured 3.6 cm)
BOWL_FLOOR_TOP_M = 0.010  # inner floor (the original's 0.8-1.1 cm)
BOWL_FLOOR_M = BOWL_FLOOR_TOP_M  # alias: the height a block's bottom rests at inside the bowl
BOWL_N_WALLS = 16
BOWL_WALL_THICKNESS_M = 0.010
BOWL_WALL_TILT_RAD = math.radians(18.0)
BOWL_SOLREF = (0.004, 1.0)
BOWL_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
_BOWL_OUTER_APOTHEM_M = 0.0575  # outer face at the top: 0.115 m across flats

# Wall box geometry, in (radial r, height z) of the wall's own vertical plane. The box's long
# axis is tilted outward by the tilt; its outer-bottom edge is the bowl's lowest point (z = 0)
# and its inner-top edge the highest (z = BOWL_HEIGHT_M).
_SIN, _COS = math.sin(BOWL_WALL_TILT_RAD), math.cos(BOWL_WALL_TILT_RAD)
_T = BOWL_WALL_THICKNESS_M
_WALL_LENGTH = (BOWL_HEIGHT_M - _T * _SIN) / _COS
_WALL_Z = _T / 2 * _SIN + _WALL_LENGTH / 2 * _COS
_WALL_R = _BOWL_OUTER_APOTHEM_M - _T / 2 * _COS - _WALL_LENGTH / 2 * _SIN
# Tangential width: the outer top edges of neighbouring walls meet at the polygon's corners.
_WALL_WIDTH = 2 * _BOWL_OUTER_APOTHEM_M * math.tan(math.pi / BOWL_N_WALLS)
_INNER_BOTTOM_R = _WALL_R - _T / 2 * _COS - _WALL_LENGTH / 2 * _SIN  # at z = T sin(tilt)
_OUTER_BOTTOM_R = _WALL_R + _T / 2 * _COS - _WALL_LENGTH / 2 * _SIN  # at z = 0


def _inner_apothem(z: float) -> float:
    return _INNER_BOTTOM_R + (z - _T * _SIN) * _SIN / _COS


BOWL_INNER_FLOOR_RADIUS_M = _inner_apothem(BOWL_FLOOR_TOP_M)  # inside, at the floor (flats)
BOWL_INNER_RIM_RADIUS_M = _inner_apothem(BOWL_HEIGHT_M)  # inside, at the rim (flats)
# Outer radius (to the polygon's corners): the footprint used for spawning. ~0.117 m across.
BOWL_RADIUS_M = math.hypot(_BOWL_OUTER_APOTHEM_M, _WALL_WIDTH / 2)
# The octagonal floor plate reaches past the inner wall's corners at the floor top (so no gap
# shows from inside) and keeps its own corners inside the walls' outer face at z = 0.
_FLOOR_PLANKS = 4
_FLOOR_MIN = BOWL_INNER_FLOOR_RADIUS_M / math.cos(math.pi / BOWL_N_WALLS)
_FLOOR_MAX = _OUTER_BOTTOM_R * math.cos(math.pi / (2 * _FLOOR_PLANKS))
_FLOOR_APOTHEM = (_FLOOR_MIN + _FLOOR_MAX) / 2
assert _FLOOR_MIN < _FLOOR_MAX
assert BOWL_INNER_FLOOR_RADIUS_M > BLOCK_SIZE_M / math.sqrt(2)  # a block fits at any yaw


def yaw_quat(yaw: float) -> list[float]:
    """MuJoCo (w, x, y, z) quaternion of a rotation by ``yaw`` about +z."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def _axis_angle_quat(axis: Sequence[float], angle: float) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, dtype=float), angle)
    return q


def _rgba(rgba: Sequence[float]) -> list[float]:
    values = [float(v) for v in rgba]
    if len(values) == 3:
        values.append(1.0)
    if len(values) != 4:
        raise ValueError(f"rgba needs 3 or 4 values, got {rgba!r}")
    return values


def _check_name(spec: mujoco.MjSpec, name: str) -> None:
    if not name:
        raise ValueError("object name must be non-empty")
    if spec.body(name) is not None:
        raise ValueError(f"the spec already has a body named {name!r}")


# Collision bits: bowl walls (bit 2) touch blocks, bowls and the cup but never the floor (bit 1),
# which the bowl's floor plate already rests on; that drops ~80 useless wall-floor contacts
# per movable bowl.
CONTACT_BODY = 1
CONTACT_WALL = 2


def add_block(spec: mujoco.MjSpec, name: str, rgba: Sequence[float], *,
              pos: Sequence[float] = (0.0, 0.0, BLOCK_SIZE_M / 2), yaw: float = 0.0
              ) -> mujoco.MjsBody:
    """A 4 cm, 0.01 kg cube on a free joint; body, joint and geom all named ``name``.

    ``pos`` is the block centre (resting on the table: z = 0.02).
    """
    _check_name(spec, name)
    body = spec.worldbody.add_body()
    body.name = name
    body.pos = [float(v) for v in pos]
    body.quat = yaw_quat(yaw)
    joint = body.add_freejoint()
    joint.name = name
    geom = body.add_geom()
    geom.name = name
    geom.type = mujoco.mjtGeom.mjGEOM_BOX
    geom.size = [BLOCK_SIZE_M / 2] * 3
    geom.mass = BLOCK_MASS_KG
    geom.friction = [BLOCK_FRICTION, 0.005, 0.0001]
    geom.condim = 3
    geom.contype, geom.conaffinity = CONTACT_BODY, CONTACT_BODY | CONTACT_WALL
    geom.rgba = _rgba(rgba)
    return body


def add_bowl(spec: mujoco.MjSpec, name: str, rgba: Sequence[float], fixed: bool, *,
             pos: Sequence[float] = (0.0, 0.0, 0.0), yaw: float = 0.0) -> mujoco.MjsBody:
    """A bowl of the original's scaled size, 4 + ``BOWL_N_WALLS`` box geoms, 0.1 kg.

    ``pos`` is the body origin: the centre of the bowl's underside, and the scoring target
    point. ``fixed=True`` gives no joint (welded to the world, like the original's
    ``useFixedBase`` target bowls); ``fixed=False`` a free joint named ``name`` (distractor
    bowls, movable and graspable).
    """
    _check_name(spec, name)
    body = spec.worldbody.add_body()
    body.name = name
    body.pos = [float(v) for v in pos]
    body.quat = yaw_quat(yaw)
    if not fixed:
        joint = body.add_freejoint()
        joint.name = name
    color = _rgba(rgba)

    plank_half = (_FLOOR_APOTHEM, _FLOOR_APOTHEM * math.tan(math.pi / (2 * _FLOOR_PLANKS)),
                  BOWL_FLOOR_TOP_M / 2)
    wall_half = (_T / 2, _WALL_WIDTH / 2, _WALL_LENGTH / 2)
    volume = 8 * (_FLOOR_PLANKS * math.prod(plank_half) + BOWL_N_WALLS * math.prod(wall_half))
    density = BOWL_MASS_KG / volume  # MuJoCo sums geom masses (overlaps count twice): 0.1 kg

    def _geom(geom_name: str) -> mujoco.MjsGeom:
        g = body.add_geom()
        g.name = f"{name}/{geom_name}"
        g.density = density
        g.friction = [BOWL_FRICTION, 0.005, 0.0001]
        g.condim = 3
        g.priority = 1
        g.contype, g.conaffinity = CONTACT_BODY, CONTACT_BODY | CONTACT_WALL
        g.solref = list(BOWL_SOLREF)
        g.solimp = list(BOWL_SOLIMP)
        g.rgba = color
        return g

    for k in range(_FLOOR_PLANKS):  # full-diameter planks at 0, 45, 90, 135 deg: an octagon
        plank = _geom(f"floor_{k}")
        plank.type = mujoco.mjtGeom.mjGEOM_BOX
        plank.size = list(plank_half)
        plank.pos = [0.0, 0.0, plank_half[2]]
        plank.quat = yaw_quat(math.pi * k / _FLOOR_PLANKS)

    for i in range(BOWL_N_WALLS):
        phi = 2 * math.pi * i / BOWL_N_WALLS
        radial = np.array([math.cos(phi), math.sin(phi), 0.0])
        tangent = np.array([-math.sin(phi), math.cos(phi), 0.0])
        # Turn the box's x to the radial direction, then tilt its top outward (about tangent).
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, _axis_angle_quat(tangent, BOWL_WALL_TILT_RAD),
                           _axis_angle_quat((0.0, 0.0, 1.0), phi))
        wall = _geom(f"wall_{i:02d}")
        wall.contype = wall.conaffinity = CONTACT_WALL
        wall.type = mujoco.mjtGeom.mjGEOM_BOX
        wall.size = list(wall_half)
        wall.pos = list(radial * _WALL_R + np.array([0.0, 0.0, _WALL_Z]))
        wall.quat = list(q)
    return body
