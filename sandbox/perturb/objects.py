"""Perturbation factors that change the objects on the board: the blocks' size, and
distractor objects that no instruction names.

Both act at reset, after the task has placed the episode's objects (the same layout and
instruction as the unperturbed episode), and keep clear of every object's footprint.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from sandbox.perturb.factor import DERIVED_FIELDS, FactorDoc, Scene, SceneFactor
from sandbox.perturb.geometry import (
    SCALED_FIELDS,
    footprint,
    geom_points,
    overlap,
    scale_geometry,
)


def _groups(model: mujoco.MjModel, objects: dict[str, np.ndarray]) -> list[list[str]]:
    """The objects in order, grouped where they share a mesh (a mesh has one size)."""
    groups: list[tuple[set[int], list[str]]] = []
    for name, geoms in objects.items():
        meshes = {int(model.geom_dataid[g]) for g in geoms
                  if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH}
        joined = [g for g in groups if g[0] & meshes]
        for g in joined:
            groups.remove(g)
        merged = (meshes.union(*(g[0] for g in joined)),
                  [n for g in joined for n in g[1]] + [name])
        groups.append(merged)
    order = list(objects)
    return sorted((sorted(g[1], key=order.index) for g in groups),
                  key=lambda names: order.index(names[0]))


def _scaled(outline: np.ndarray, origin: np.ndarray, scale: float) -> np.ndarray:
    return origin + scale * (outline - origin)


class BlockSize(SceneFactor):
    name = "block_size"
    refresh_constants = True
    touches = (*SCALED_FIELDS, "body_inertia", *DERIVED_FIELDS)
    doc = FactorDoc("physics", "each block's size (footprint and height alike, about the "
                    "centre of its base), scaled log-uniformly: what the camera sees and what "
                    "the pusher or gripper meets. A block grows only as far as the layout leaves "
                    "room (2 mm from every other object) and keeps its mass (`block_mass` is "
                    "its own factor); blocks sharing a mesh (Block-8's two of each shape) share "
                    "a size; CLIPort's bowls keep theirs",
                    ("x1/1.1-1.1", "x1/1.25-1.25", "x1/1.4-1.4"),
                    rules="the footprints change, and so how close two blocks can come; the "
                          "success thresholds stay the original's (distances between centres)")
    FACTOR = (1.0, 1.1, 1.25, 1.4)

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        m, d = scene.model, scene.data
        mujoco.mj_kinematics(m, d)
        resized = scene.task.resizable_objects(m)
        outlines = {n: footprint(m, d, g) for n, g in scene.objects.items()}
        origins = {n: d.xpos[m.geom_bodyid[g[0]], :2].copy() for n, g in scene.objects.items()}
        drawn: dict[str, float] = {}
        for group in _groups(m, resized):
            target = float(np.exp(rng.uniform(-1.0, 1.0) * np.log(self.FACTOR[level])))
            scale = self._room(group, target, outlines, origins)
            for name in group:
                outlines[name] = _scaled(outlines[name], origins[name], scale)
                drawn[name] = round(scale, 5)
            meshes = {int(m.geom_dataid[g]) for n in group for g in resized[n]
                      if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH}
            for name in group:          # (before any of the group's geometry is scaled)
                _keep_base(m, d, resized[name], scale)
            for i, name in enumerate(group):
                scale_geometry(m, resized[name], scale, meshes if i == 0 else ())
            scene.meshes |= meshes
        return {"scale": drawn}

    @staticmethod
    def _room(group: list[str], target: float, outlines: dict[str, np.ndarray],
              origins: dict[str, np.ndarray]) -> float:
        """``target`` where it shrinks the group, else the largest scale up to it at which
        the group's footprints stay clear of every other object's and of each other."""
        if target <= 1.0:
            return target

        def clear(scale: float) -> bool:
            mine = {n: _scaled(outlines[n], origins[n], scale) for n in group}
            others = [o for n, o in outlines.items() if n not in mine]
            rest = list(mine.values())
            return not any(overlap(a, b) for i, a in enumerate(rest)
                           for b in others + rest[i + 1:])

        if clear(target):
            return target
        low, high = 1.0, target
        if not clear(low):
            return 1.0
        for _ in range(16):
            mid = 0.5 * (low + high)
            low, high = (mid, high) if clear(mid) else (low, mid)
        return low


BASE_TOLERANCE_M = 0.001


def _keep_base(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray,
               scale: float) -> None:
    """Move the free body of ``geoms`` so that its lowest point stays where it is when the body
    is scaled about its origin by ``scale``. A body whose origin is its base (within
    ``BASE_TOLERANCE_M``: a settled block tilts a little) stays put."""
    body = int(model.geom_bodyid[geoms[0]])
    joint = int(model.body_jntadr[body])
    if joint < 0 or model.jnt_type[joint] != mujoco.mjtJoint.mjJNT_FREE:
        return
    bottom = min(float(geom_points(model, data, int(g))[:, 2].min()) for g in geoms)
    z = int(model.jnt_qposadr[joint]) + 2
    if data.qpos[z] - bottom > BASE_TOLERANCE_M:
        data.qpos[z] = bottom + scale * (data.qpos[z] - bottom)


class Distractors(SceneFactor):
    name = "distractors"
    touches = ("body_pos", "body_quat", "geom_type", "geom_size", "geom_rgba")
    doc = FactorDoc("vision", "objects that no instruction names (spheres, upright cylinders, "
                    "lying capsules and ellipsoids, 2-4 cm, in colours drawn from a palette), "
                    "placed on the board clear of every object. They are seen but do not "
                    "collide: the task's physics and the oracle's plans stay as they are",
                    ("1 distractor", "2 distractors", "4 distractors"),
                    rules="none: the instructions name only the task's objects; the distractors "
                          "are background in the object masks")
    COUNT = (0, 1, 2, 4)
    PREFIX = "perturb_distractor_"
    MARGIN_M = 0.03            # kept from the board's edges
    PALETTE = ((0.92, 0.92, 0.90), (0.55, 0.55, 0.55), (0.08, 0.08, 0.08), (0.55, 0.35, 0.18),
               (0.50, 0.20, 0.62), (1.00, 0.55, 0.05), (1.00, 0.60, 0.72), (0.15, 0.80, 0.80))
    SHAPES = ("sphere", "cylinder", "capsule", "ellipsoid")

    def applies_to(self, task, model, controller) -> str | None:
        return None if len(task.surface_geoms(model)) else "the scene has no board or table"

    def edit_spec(self, spec: mujoco.MjSpec, task, level: int) -> None:
        for i in range(self.COUNT[level]):
            body = spec.worldbody.add_body(name=f"{self.PREFIX}{i}", pos=[0, 0, -1])
            body.add_geom(name=f"{self.PREFIX}{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                          size=[0.015, 0, 0], contype=0, conaffinity=0, group=0,
                          rgba=[*self.PALETTE[0], 1.0])

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        m, d = scene.model, scene.data
        mujoco.mj_kinematics(m, d)
        surface = int(scene.surface_geoms[0])
        centre, half = d.geom_xpos[surface, :2], m.geom_size[surface, :2] - self.MARGIN_M
        top = float(d.geom_xpos[surface, 2] + m.geom_size[surface, 2])
        taken = [footprint(m, d, g) for g in scene.objects.values()]
        placed = []
        for i in range(self.COUNT[level]):
            geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{self.PREFIX}{i}")
            placed.append(self._place(m, geom, rng, centre, half, top, taken))
        return {"objects": placed}

    def _place(self, m: mujoco.MjModel, geom: int, rng: np.random.Generator,
               centre: np.ndarray, half: np.ndarray, top: float,
               taken: list[np.ndarray]) -> dict[str, Any]:
        shape = self.SHAPES[int(rng.integers(len(self.SHAPES)))]
        colour = self.PALETTE[int(rng.integers(len(self.PALETTE)))]
        radius = float(rng.uniform(0.010, 0.020))
        size, extent, lift, tilt = _shape(shape, radius, rng)
        yaw = float(rng.uniform(0.0, np.pi))
        corners = np.array([[sx * extent[0], sy * extent[1]]
                            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        body = int(m.geom_bodyid[geom])
        for _ in range(200):
            xy = centre + rng.uniform(-1.0, 1.0, size=2) * half
            outline = xy + corners @ rot.T
            if not any(overlap(outline, t, 0.01) for t in taken):
                break
        else:                                   # no room: left out of sight under the board
            return {"shape": shape, "placed": False}
        taken.append(outline)
        m.geom_type[geom] = getattr(mujoco.mjtGeom, f"mjGEOM_{shape.upper()}")
        m.geom_size[geom] = size
        m.geom_rgba[geom] = [*colour, 1.0]
        m.body_pos[body] = [xy[0], xy[1], top + lift]
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]), tilt)
        m.body_quat[body] = quat
        return {"shape": shape, "placed": True, "xy": np.round(xy, 5).tolist(),
                "size": np.round(size, 5).tolist(), "rgb": list(colour),
                "yaw_deg": round(float(np.rad2deg(yaw)), 3)}


def _shape(shape: str, radius: float, rng: np.random.Generator):
    """A shape's ``geom_size``, its half extent in xy (before the yaw), its centre's height
    above the surface and its tilt (a quaternion): resting on the board."""
    upright = np.array([1.0, 0.0, 0.0, 0.0])
    if shape == "sphere":
        return np.array([radius, 0, 0]), (radius, radius), radius, upright
    if shape == "cylinder":
        height = float(rng.uniform(0.01, 0.02))
        return np.array([radius, height, 0]), (radius, radius), height, upright
    if shape == "capsule":                 # lying along x: turned 90 deg about y
        length = float(rng.uniform(0.01, 0.02))
        lying = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])
        return np.array([radius, length, 0]), (radius + length, radius), radius, lying
    axes = np.array([radius, radius * rng.uniform(0.5, 1.0), radius * rng.uniform(0.5, 0.9)])
    return axes, (axes[0], axes[1]), float(axes[2]), upright


OBJECT_FACTORS = (BlockSize(), Distractors())
