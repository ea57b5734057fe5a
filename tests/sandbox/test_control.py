"""mink IK control of the xArm6 pusher on real physics: tracking in the plane, height held."""

import mujoco
import numpy as np
import pytest

import sandbox  # noqa: F401
from sandbox.control import IKSolver, PlanarPushController, PlanarWorkspace
from sandbox.robots.xarm6 import HOME_QPOS, TOOL_DOWN_QUAT, xarm6
from sandbox.scene import TabletopConfig, attach_robot, tabletop

WORKSPACE = PlanarWorkspace((0.15, 0.6), (-0.3048, 0.3048), 0.145,
                            tool_quat_wxyz=tuple(TOOL_DOWN_QUAT))


@pytest.fixture()
def arm():
    spec = tabletop(TabletopConfig(timestep_s=0.004))
    robot = xarm6()
    attach_robot(spec, robot)
    model = spec.compile()
    data = mujoco.MjData(model)
    return model, data, PlanarPushController(robot, model, WORKSPACE)


def test_home_pose_is_the_originals_effector_pose():
    """The original's INITIAL_JOINT_POSITIONS put link 6 at z = 0.1447, tool down."""
    ik = IKSolver(xarm6())
    ik.set_q(HOME_QPOS)
    pose = ik.effector_pose()
    assert abs(pose.translation()[2] - 0.1447) < 1.5e-3
    np.testing.assert_allclose(pose.rotation().as_matrix(), np.diag([-1.0, 1.0, -1.0]), atol=0.02)


def test_ik_converges_to_random_targets():
    ik = IKSolver(xarm6())
    rng = np.random.default_rng(0)
    for _ in range(10):
        ik.set_q(HOME_QPOS)
        target = np.array([rng.uniform(0.2, 0.55), rng.uniform(-0.25, 0.25), 0.145])
        ik.converge(target, TOOL_DOWN_QUAT)
        assert np.linalg.norm(ik.effector_pose().translation() - target) < 1e-3


def test_pusher_tracks_a_planar_path_at_constant_height(arm):
    model, data, ctl = arm
    ctl.reset(model, data, np.array([0.35, 0.0]), HOME_QPOS)
    errors, heights = [], []
    for k in range(120):  # a 0.1 m-radius circle at 0.3 m/s
        angle = 0.3 * (k + 1)
        desired = np.array([0.35 + 0.1 * np.sin(angle), 0.1 * (1 - np.cos(angle))])
        ctl.step(model, data, desired - ctl.target_xy)
        xyz = ctl.effector_xyz(data)
        errors.append(np.linalg.norm(xyz[:2] - ctl.target_xy))
        heights.append(xyz[2])
    errors, heights = np.array(errors), np.array(heights)
    assert errors.mean() < 3e-3 and errors.max() < 8e-3, (errors.mean(), errors.max())
    assert np.abs(heights - 0.145).max() < 4e-3
    # The pusher tip (not only the flange) stays ~9 mm above the table.
    tip = data.site_xpos[model.site("xarm6/pusher_tip").id]
    assert 0.004 < tip[2] < 0.014


def test_full_speed_steps_track_within_a_centimetre(arm):
    model, data, ctl = arm
    ctl.reset(model, data, np.array([0.3, -0.1]), HOME_QPOS)
    rng = np.random.default_rng(1)
    errors = []
    for _ in range(100):
        ctl.step(model, data, rng.uniform(-0.1, 0.1, 2))
        errors.append(np.linalg.norm(ctl.effector_xyz(data)[:2] - ctl.target_xy))
    assert np.mean(errors) < 5e-3 and np.max(errors) < 0.02, (np.mean(errors), np.max(errors))


def test_control_period_must_divide_into_substeps():
    spec = tabletop(TabletopConfig(timestep_s=0.003))
    robot = xarm6()
    attach_robot(spec, robot)
    with pytest.raises(ValueError, match="multiple"):
        PlanarPushController(robot, spec.compile(), WORKSPACE, control_hz=7.0)
