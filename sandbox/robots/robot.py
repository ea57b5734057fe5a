"""What the scene and the IK controller need to know about an arm."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass
class RobotDescription:
    """An arm plus its tool as a standalone MjSpec, with the names control needs.

    ``spec`` is the arm to attach to a scene (attaching consumes it); ``ik_model`` is the same
    arm compiled on its own, for IK. Once attached with ``prefix``, joints are ``prefix + joint``.
    """

    name: str
    spec: mujoco.MjSpec
    ik_model: mujoco.MjModel
    joints: tuple[str, ...]
    effector_site: str
    home_qpos: np.ndarray
    prefix: str = ""

    def scene_name(self, local: str) -> str:
        return self.prefix + local

    def geoms(self, model: mujoco.MjModel) -> np.ndarray:
        """Ids of the arm's and tool's visible geoms in a scene it was attached to."""
        if not self.prefix:
            raise ValueError(f"robot {self.name!r} has no prefix; its geoms cannot be told apart")
        ids = [g for g in range(model.ngeom)
               if model.body(model.geom_bodyid[g]).name.startswith(self.prefix)]
        return np.asarray(ids, dtype=int)
