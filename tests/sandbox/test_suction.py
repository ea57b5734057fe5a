"""Suction by runtime weld on real physics: the UR5e drives its cup onto 4 cm, 10 g cubes."""

from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

import sandbox  # noqa: F401
from sandbox.control import ArmBinding, IKConfig, IKSolver
from sandbox.robots.ur5e import CUP_BODY, CUP_GEOM, HOME_QPOS, MENAGERIE_ENV, TOOL_DOWN_QUAT, ur5e
from sandbox.scene import TabletopConfig, attach_robot, tabletop
from sandbox.suction import Suction, add_suction_welds

CUBES = {"cube_0": (0.5, 0.0), "cube_1": (0.6, 0.2), "cube_2": (0.4, -0.25)}
BOX_XY, BOX_HALF = (0.45, 0.3), 0.03
DT = 0.002


@dataclass
class Scene:
    model: mujoco.MjModel
    data: mujoco.MjData
    arm: ArmBinding
    ik: IKSolver
    suction: Suction

    def pos(self, body: str) -> np.ndarray:
        return self.data.xpos[self.model.body(body).id].copy()

    def tip(self) -> np.ndarray:
        return self.arm.effector_xyz(self.data)

    def step(self, seconds: float) -> None:
        mujoco.mj_step(self.model, self.data, round(seconds / DT))

    def move(self, target, speed: float = 0.3, settle_s: float = 0.3) -> None:
        """Straight line at ``speed``, IK every 10 ms, then settle."""
        start = self.tip()
        target = np.asarray(target, float)
        n = max(1, int(np.linalg.norm(target - start) / (speed * 0.01)))
        for k in range(1, n + 1):
            q = self.ik.converge(start + (target - start) * k / n, TOOL_DOWN_QUAT, max_iters=5)
            self.data.ctrl[self.arm.actuator_ids] = q
            self.step(0.01)
        self.step(settle_s)

    def descend(self, until, floor_z: float = -0.02) -> bool:
        """CLIPort's descent: the target steps down 1 mm at a time (0.1 m/s) until ``until``."""
        xy, z = self.tip()[:2], self.tip()[2]
        while z > floor_z:
            z -= 0.001
            q = self.ik.converge(np.array([*xy, z]), TOOL_DOWN_QUAT, max_iters=5)
            self.data.ctrl[self.arm.actuator_ids] = q
            for _ in range(5):
                mujoco.mj_step(self.model, self.data)
                if until():
                    return True
        return False


def add_cube(spec: mujoco.MjSpec, name: str, xy) -> None:
    body = spec.worldbody.add_body()
    body.name = name
    body.pos = [*xy, 0.02]
    body.add_freejoint().name = name
    geom = body.add_geom()
    geom.name = name
    geom.type = mujoco.mjtGeom.mjGEOM_BOX
    geom.size = [0.02, 0.02, 0.02]
    geom.mass = 0.01
    geom.friction = [1.0, 0.005, 0.0001]


@pytest.fixture()
def scene(monkeypatch) -> Scene:
    monkeypatch.delenv(MENAGERIE_ENV, raising=False)
    spec = tabletop(TabletopConfig(timestep_s=DT))
    robot = ur5e()
    attach_robot(spec, robot)
    for name, xy in CUBES.items():
        add_cube(spec, name, xy)
    box = spec.worldbody.add_body()  # fixed to the world, like CLIPort's target bowls
    box.name = "fixed_box"
    box.pos = [*BOX_XY, BOX_HALF]
    geom = box.add_geom()
    geom.name = "fixed_box"
    geom.type = mujoco.mjtGeom.mjGEOM_BOX
    geom.size = [BOX_HALF] * 3
    geom.friction = [1.0, 0.005, 0.0001]
    add_suction_welds(spec, robot.scene_name(CUP_BODY), list(CUBES))
    model = spec.compile()
    data = mujoco.MjData(model)
    arm = ArmBinding(robot, model)
    arm.set_joints(data, HOME_QPOS)
    mujoco.mj_forward(model, data)
    ik = IKSolver(robot, IKConfig(posture_cost=1e-3))
    suction = Suction(model, robot.scene_name(CUP_BODY), robot.scene_name(CUP_GEOM), list(CUBES))
    s = Scene(model, data, arm, ik, suction)
    s.step(0.2)  # let the cubes settle on the table
    return s


def pick(s: Scene, name: str) -> np.ndarray:
    """Above the cube, down to contact, activate; returns the cube position at the grasp."""
    s.move([*s.pos(name)[:2], 0.15])
    assert not s.suction.cup_in_contact(s.data)
    assert s.descend(lambda: s.suction.cup_in_contact(s.data))
    assert s.suction.touching(s.data) == name
    grasped_at = s.pos(name)
    assert s.suction.activate(s.data)
    return grasped_at


def test_welds_are_added_inactive_one_per_graspable_object(scene):
    m, d = scene.model, scene.data
    names = [m.equality(i).name for i in range(m.neq)]
    assert names == [f"suction/{c}" for c in CUBES]
    assert all(m.eq_type[i] == mujoco.mjtEq.mjEQ_WELD for i in range(m.neq))
    assert not m.eq_active0.any() and not d.eq_active.any()
    assert scene.suction.held is None


def test_activate_in_free_air_welds_nothing(scene):
    s = scene
    assert not s.suction.cup_in_contact(s.data) and s.suction.touching(s.data) is None
    assert s.suction.activate(s.data) is False
    assert s.suction.held is None and not s.data.eq_active.any()
    before = {c: s.pos(c) for c in CUBES}
    s.move(s.tip() + [0, 0, -0.05])
    for c in CUBES:
        np.testing.assert_allclose(s.pos(c), before[c], atol=1e-4)


def test_suction_lifts_a_cube_only_when_the_cup_touches_it(scene):
    s = scene
    s.move([*CUBES["cube_0"], 0.15])  # 6 cm above the cube top: no contact, no grasp
    assert s.suction.activate(s.data) is False
    grasped_at = pick(s, "cube_0")
    assert s.suction.held == "cube_0"
    assert s.data.eq_active.tolist() == [1, 0, 0]
    assert abs(s.tip()[2] - 0.04) < 3e-3  # the cup stopped on the cube top
    s.move(s.tip() + [0, 0, 0.2], settle_s=0.5)
    lifted = s.pos("cube_0")
    np.testing.assert_allclose(lifted, grasped_at + [0, 0, 0.2], atol=3e-3)
    assert not s.suction.held_object_in_contact(s.data)
    for c in ("cube_1", "cube_2"):
        np.testing.assert_allclose(s.pos(c)[:2], CUBES[c], atol=1e-3)
        assert abs(s.pos(c)[2] - 0.02) < 2e-3
    # Carried sideways it keeps the pose it was grasped at, in the cup frame.
    s.move([0.55, -0.15, 0.25])
    np.testing.assert_allclose(s.pos("cube_0"), s.tip() + [0, 0, -0.02], atol=3e-3)


def test_release_drops_the_cube_back_on_the_table(scene):
    s = scene
    pick(s, "cube_0")
    s.move(s.tip() + [0, 0, 0.2])
    assert s.pos("cube_0")[2] > 0.2
    s.suction.release(s.data)
    assert s.suction.held is None and not s.data.eq_active.any()
    s.step(1.0)
    cube = s.pos("cube_0")
    assert abs(cube[2] - 0.02) < 2e-3, cube
    np.testing.assert_allclose(cube[:2], CUBES["cube_0"], atol=0.02)
    assert s.suction.activate(s.data) is False  # the cup is 0.2 m above it now


def test_the_fixed_box_is_never_lifted(scene):
    s = scene
    s.move([*BOX_XY, 0.15])
    assert s.descend(lambda: s.suction.cup_in_contact(s.data))
    assert abs(s.tip()[2] - 2 * BOX_HALF) < 3e-3
    assert s.suction.touching(s.data) is None
    assert s.suction.activate(s.data) is False
    assert s.suction.held is None and not s.data.eq_active.any()
    s.move(s.tip() + [0, 0, 0.2])
    assert not s.suction.cup_in_contact(s.data)


def test_a_held_cube_touching_the_table_is_detected(scene):
    s = scene
    pick(s, "cube_1")
    s.move(s.tip() + [0, 0, 0.2])
    s.move([0.55, -0.15, 0.25])
    assert not s.suction.held_object_in_contact(s.data)
    assert s.descend(lambda: s.suction.held_object_in_contact(s.data))
    cube = s.pos("cube_1")
    assert abs(cube[2] - 0.02) < 3e-3, cube
    floor = s.model.geom("floor").id
    cube_geom = s.model.geom("cube_1").id
    pairs = {tuple(sorted(g)) for g in s.data.contact.geom[: s.data.ncon].tolist()}
    assert tuple(sorted((floor, cube_geom))) in pairs
    s.suction.release(s.data)
    s.move(s.tip() + [0, 0, 0.1])
    np.testing.assert_allclose(s.pos("cube_1")[:2], [0.55, -0.15], atol=5e-3)
    assert abs(s.pos("cube_1")[2] - 0.02) < 2e-3


def test_reset_switches_every_weld_off(scene):
    s = scene
    pick(s, "cube_2")
    mujoco.mj_resetData(s.model, s.data)
    assert not s.data.eq_active.any()
    s.suction.reset(s.data)
    assert s.suction.held is None


def test_a_weld_that_does_not_join_the_cup_is_rejected():
    spec = tabletop(TabletopConfig())
    add_cube(spec, "cube", (0.5, 0.0))
    add_cube(spec, "other", (0.6, 0.0))
    add_suction_welds(spec, "other", ["cube"])
    model = spec.compile()
    with pytest.raises(ValueError, match="not a weld"):
        Suction(model, "cube", "cube", ["cube"])
