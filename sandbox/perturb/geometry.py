"""The objects' geometry as the size and distractor factors need it: footprints on the board
(convex outlines in the world's xy plane, tested for overlap) and scaling an object in the
compiled model in place, exactly as compiling it at that scale would.

Scaling in place keeps the model (and so every renderer, controller and index bound to it)
while an episode's objects change size: the model's arrays that a compiled scale changes are
scaled here (a test compares every array against a model compiled from a scaled spec), and the
meshes must then be uploaded to each renderer again (``Renderer.upload``).
"""

from __future__ import annotations

from collections.abc import Iterable

import cv2
import mujoco
import numpy as np

CLEARANCE_M = 0.002
"""The gap kept between footprints (LanguageTable's spawn keeps the same)."""


def _box_corners(half: np.ndarray) -> np.ndarray:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return signs * half


def geom_points(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> np.ndarray:
    """(n, 3) world points whose convex hull contains the geom: a mesh's vertices, else the
    corners of its bounding box (``geom_aabb``)."""
    mesh = int(model.geom_dataid[geom])
    if model.geom_type[geom] == mujoco.mjtGeom.mjGEOM_MESH and mesh >= 0:
        adr, num = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        local = model.mesh_vert[adr:adr + num].astype(float)
    else:
        centre, half = model.geom_aabb[geom, :3], model.geom_aabb[geom, 3:]
        local = centre + _box_corners(half)
    rot = data.geom_xmat[geom].reshape(3, 3)
    return data.geom_xpos[geom] + local @ rot.T


def footprint(model: mujoco.MjModel, data: mujoco.MjData, geoms: Iterable[int]) -> np.ndarray:
    """The convex outline (k, 2) of ``geoms`` seen from above, in world metres."""
    points = np.concatenate([geom_points(model, data, int(g))[:, :2] for g in geoms])
    hull = cv2.convexHull(points.astype(np.float32)).reshape(-1, 2)
    return hull.astype(float)


def overlap(a: np.ndarray, b: np.ndarray, clearance: float = CLEARANCE_M) -> bool:
    """Whether convex outlines ``a`` and ``b`` come closer than ``clearance`` (separating
    axes: they are apart when one edge normal of either separates them by the clearance)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        lengths = np.linalg.norm(normals, axis=1)
        for n in normals[lengths > 1e-12] / lengths[lengths > 1e-12, None]:
            pa, pb = a @ n, b @ n
            if pa.max() + clearance <= pb.min() or pb.max() + clearance <= pa.min():
                return False
    return True


def scale_geometry(model: mujoco.MjModel, geoms: np.ndarray, scale: float,
                   meshes: Iterable[int] = ()) -> None:
    """Scale ``geoms`` (all of one body) about their body's origin by ``scale``, with the
    ``meshes`` they use (scale each mesh once: geoms may share one), the body's centre of mass
    and its inertia (its mass kept: ``block_mass`` is its own factor). The derived constants
    (``mj_setConst``) must be refreshed afterwards."""
    for mesh in meshes:
        adr, num = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        model.mesh_vert[adr:adr + num] *= scale
        model.mesh_pos[mesh] *= scale
        model.mesh_scale[mesh] *= scale
        adr, num = int(model.mesh_bvhadr[mesh]), int(model.mesh_bvhnum[mesh])
        model.bvh_aabb[adr:adr + num] *= scale
    model.geom_size[geoms] *= scale
    model.geom_aabb[geoms] *= scale
    model.geom_rbound[geoms] *= scale
    model.geom_pos[geoms] *= scale
    for body in np.unique(model.geom_bodyid[geoms]):
        model.body_ipos[body] *= scale
        model.body_inertia[body] *= scale ** 2
        adr, num = int(model.body_bvhadr[body]), int(model.body_bvhnum[body])
        model.bvh_aabb[adr:adr + num] *= scale


SCALED_FIELDS = ("mesh_vert", "mesh_pos", "mesh_scale", "bvh_aabb", "geom_size", "geom_aabb",
                 "geom_rbound", "geom_pos", "body_ipos", "body_inertia")
"""The model's arrays ``scale_geometry`` changes."""
