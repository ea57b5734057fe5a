"""Suction as real physics: one runtime weld per graspable object, switched on at grasp time.

CLIPort's suction welds the touched rigid body to the tip with a fixed constraint at their
current relative pose, and removes it on release. Here each graspable object body gets an
inactive ``weld`` equality (cup body <-> object body), named ``suction/<object>``, when the
scene is built. ``Suction.activate`` writes the current pose of the object in the cup frame
into that weld and switches it on; nothing is tuned and the grasp is deterministic. Objects
that must not be picked (CLIPort's fixed target bowls) are simply left out of
``object_bodies``: touching them grasps nothing.

MuJoCo keeps the weld's relative pose in the *model* (``model.eq_data``) and its on/off state
in the *data* (``data.eq_active``, MuJoCo >= 3). ``activate`` therefore rewrites the model's
pose for that weld: data instances that share the model share the pose of a held object.
``mj_resetData`` switches every weld off again (``eq_active0`` is 0); call ``reset`` with it.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

WELD_PREFIX = "suction/"


def weld_name(object_body: str) -> str:
    return WELD_PREFIX + object_body


def add_suction_welds(spec: mujoco.MjSpec, cup_body: str, object_bodies: Sequence[str]) -> None:
    """Add one inactive weld ``suction/<object>`` between ``cup_body`` and each object body."""
    for name in object_bodies:
        eq = spec.add_equality()
        eq.name = weld_name(name)
        eq.type = mujoco.mjtEq.mjEQ_WELD
        eq.objtype = mujoco.mjtObj.mjOBJ_BODY
        eq.name1 = cup_body
        eq.name2 = name
        eq.active = False


class Suction:
    """The suction state of one cup over a compiled scene with ``add_suction_welds`` welds."""

    def __init__(self, model: mujoco.MjModel, cup_body: str, cup_geom: str,
                 object_bodies: Sequence[str]) -> None:
        self.model = model
        self.cup_body_id = model.body(cup_body).id
        self.cup_geom_id = model.geom(cup_geom).id
        self._object_ids = {model.body(name).id: name for name in object_bodies}
        self._weld_ids = {name: model.equality(weld_name(name)).id for name in object_bodies}
        for name, eq in self._weld_ids.items():
            if (model.eq_type[eq] != mujoco.mjtEq.mjEQ_WELD
                    or model.eq_obj1id[eq] != self.cup_body_id
                    or model.eq_obj2id[eq] != model.body(name).id):
                raise ValueError(f"equality {weld_name(name)!r} is not a weld of "
                                 f"{cup_body!r} to {name!r}")
        self._held: str | None = None

    @property
    def held(self) -> str | None:
        """The object body welded to the cup, or None."""
        return self._held

    def _contact_geoms(self, data: mujoco.MjData) -> np.ndarray:
        return data.contact.geom[: data.ncon]

    def touching(self, data: mujoco.MjData) -> str | None:
        """The graspable object whose geom touches the cup geom (the deepest contact), else None."""
        best, best_dist = None, np.inf
        for k, (g1, g2) in enumerate(self._contact_geoms(data)):
            if self.cup_geom_id not in (g1, g2):
                continue
            other = g2 if g1 == self.cup_geom_id else g1
            name = self._object_ids.get(int(self.model.geom_bodyid[other]))
            dist = data.contact.dist[k]
            if name is not None and dist < best_dist:
                best, best_dist = name, dist
        return best

    def activate(self, data: mujoco.MjData) -> bool:
        """Weld the touched graspable object at its current pose in the cup frame.

        Returns whether an object is held afterwards. With no graspable object in contact it
        welds nothing and returns False (CLIPort's ``activate`` sets a flag regardless; its
        ``check_grasp`` is what this returns).
        """
        if self._held is not None:
            return True
        name = self.touching(data)
        if name is None:
            return False
        eq = self._weld_ids[name]
        obj = self.model.body(name).id
        cup_pos, cup_quat = data.xpos[self.cup_body_id], data.xquat[self.cup_body_id]
        rel_pos = data.xmat[self.cup_body_id].reshape(3, 3).T @ (data.xpos[obj] - cup_pos)
        inv_cup = np.empty(4)
        mujoco.mju_negQuat(inv_cup, cup_quat)
        rel_quat = np.empty(4)
        mujoco.mju_mulQuat(rel_quat, inv_cup, data.xquat[obj])
        # Weld eq_data: anchor (in the object frame), relpos, relquat (object in cup), torquescale.
        self.model.eq_data[eq, 0:3] = 0.0
        self.model.eq_data[eq, 3:6] = rel_pos
        self.model.eq_data[eq, 6:10] = rel_quat
        self.model.eq_data[eq, 10] = 1.0
        data.eq_active[eq] = 1
        self._held = name
        return True

    def release(self, data: mujoco.MjData) -> None:
        """Switch the weld off; the object is then free (it falls if nothing holds it)."""
        if self._held is not None:
            data.eq_active[self._weld_ids[self._held]] = 0
            self._held = None

    def snapshot(self) -> dict:
        """What the physics state does not hold: the held object and its weld's relative pose
        (the weld's on/off flag is in ``data.eq_active``)."""
        if self._held is None:
            return {"held": None}
        weld = self._weld_ids[self._held]
        return {"held": self._held, "eq_data": self.model.eq_data[weld].copy()}

    def restore(self, snap: dict) -> None:
        self._held = snap["held"]
        if self._held is not None:
            self.model.eq_data[self._weld_ids[self._held]] = snap["eq_data"]

    def reset(self, data: mujoco.MjData) -> None:
        """Switch every suction weld off (after ``mj_resetData``, or to start over)."""
        for eq in self._weld_ids.values():
            data.eq_active[eq] = 0
        self._held = None

    def held_object_in_contact(self, data: mujoco.MjData) -> bool:
        """The held object touches something other than the cup (stops the place descent)."""
        if self._held is None:
            return False
        held = self.model.body(self._held).id
        bodies = self.model.geom_bodyid
        for g1, g2 in self._contact_geoms(data):
            if self.cup_geom_id in (g1, g2):
                continue
            if bodies[g1] == held or bodies[g2] == held:
                return True
        return False

    def cup_in_contact(self, data: mujoco.MjData) -> bool:
        """The cup touches anything (stops the pick descent)."""
        geoms = self._contact_geoms(data)
        return bool(np.any(geoms == self.cup_geom_id))
