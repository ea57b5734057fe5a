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
