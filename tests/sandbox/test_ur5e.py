"""The UR5e-style arm with the suction tool: CLIPort placement, mink IK over the workspace, and
servo tracking on real physics."""

import os
from pathlib import Path

import mink
import mujoco
import numpy as np
import pytest

import sandbox
from sandbox.control import ArmBinding, IKConfig, IKSolver
from sandbox.robots import ur5e as ur5e_module
from sandbox.robots.ur5e import (
    BASE_QUAT,
    HOME_QPOS,
    JOINTS,
    MENAGERIE_ENV,
    MENAGERIE_JOINTS,
    TOOL_DOWN_QUAT,
    SuctionConfig,
    ur5e,
    ur5e_spec,
)
from sandbox.scene import TabletopConfig, attach_robot, tabletop

CLIPORT_HOME_TIP = np.array([0.487, 0.109, 0.312])
# At homej the tip sits at d1 + |a2| - d6 - tool: the UR5e's shoulder is higher than the UR5's.
UR5E_HOME_TIP_Z = 0.1625 + 0.425 - 0.0996 - 0.12
# Set where the suite runs with a menagerie model; the other tests use ours regardless.
MENAGERIE_FOLDER = os.environ.get(MENAGERIE_ENV)


@pytest.fixture(autouse=True)
def _default_model(monkeypatch):
    monkeypatch.delenv(MENAGERIE_ENV, raising=False)


def rotation_error_deg(pose: mink.SE3, quat_wxyz) -> float:
    error = mink.SO3(quat_wxyz).inverse() @ pose.rotation()
    return float(np.degrees(np.linalg.norm(error.log())))


def test_home_puts_the_tool_tip_where_cliports_is_pointing_down():
    robot = ur5e()
    assert robot.prefix == "ur5e/" and robot.effector_site == "suction_tip"
    assert robot.joints == JOINTS
    np.testing.assert_allclose(robot.home_qpos, np.array([-1, -0.5, 0.5, -0.5, -0.5, 0]) * np.pi)
    ik = IKSolver(robot)
    ik.set_q(HOME_QPOS)
    pose = ik.effector_pose()
    tip = pose.translation()
    assert np.linalg.norm(tip[:2] - CLIPORT_HOME_TIP[:2]) < 0.012, tip
    assert abs(tip[2] - UR5E_HOME_TIP_Z) < 1e-3, tip
    # Straight down, and CLIPort's tool frame up to the base yaw.
    assert pose.rotation().as_matrix()[2, 2] < -0.99999
    assert rotation_error_deg(pose, TOOL_DOWN_QUAT) < 3.0


def test_the_flange_site_points_out_of_the_flange():
    model = ur5e_spec(SuctionConfig()).compile()
    data = mujoco.MjData(model)
    data.qpos[:] = HOME_QPOS
    mujoco.mj_forward(model, data)
    flange = model.site("flange").id
    tip = model.site("suction_tip").id
    out = data.site_xmat[flange].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(data.site_xpos[tip], data.site_xpos[flange] + 0.12 * out, atol=1e-9)
    cup = model.geom("suction_cup")
    assert cup.contype[0] == 1 and cup.conaffinity[0] == 3 and cup.friction[0] == 1.0
    # Only the cup collides; the arm and the rest of the tool are visual only.
    colliding = [model.geom(i).name for i in range(model.ngeom)
                 if model.geom_contype[i] or model.geom_conaffinity[i]]
    assert colliding == ["suction_cup"]


def test_the_xml_base_yaw_is_base_quat():
    spec = mujoco.MjSpec.from_file(str(Path(sandbox.__file__).parent.parent
                                       / "assets" / "ur5e" / "ur5e.xml"))
    np.testing.assert_allclose(spec.body("base").quat, BASE_QUAT, atol=1e-6)


def workspace_targets(max_radius_high: float = 0.80) -> list[np.ndarray]:
    """CLIPort's workspace: every xy at pick heights; the prepick heights where the UR5e reaches."""
    targets = []
    for x in np.linspace(0.25, 0.75, 6):
        for y in np.linspace(-0.5, 0.5, 6):
            for z in (0.02, 0.06, 0.1, 0.2, 0.28, 0.35):
                if z <= 0.1 or np.hypot(x, y) <= max_radius_high:
                    targets.append(np.array([x, y, z]))
    return targets


def solve_all(ik: IKSolver, targets) -> tuple[np.ndarray, np.ndarray]:
    pos_err, rot_err = [], []
    for target in targets:
        ik.set_q(HOME_QPOS)
        ik.converge(target, TOOL_DOWN_QUAT, max_iters=200)
        pose = ik.effector_pose()
        pos_err.append(np.linalg.norm(pose.translation() - target))
        rot_err.append(rotation_error_deg(pose, TOOL_DOWN_QUAT))
    return np.array(pos_err), np.array(rot_err)


def test_ik_converges_over_the_workspace_tool_down():
    robot = ur5e()
    targets = workspace_targets()
    # The default posture cost (1e-2, toward homej) biases far-from-home solutions by <= 2.6 mm.
    pos, rot = solve_all(IKSolver(robot), targets)
    assert pos.mean() < 1e-3 and pos.max() < 3e-3, (pos.mean(), pos.max())
    assert rot.max() < 0.1
    # With a weaker posture pull the solutions are exact.
    pos, rot = solve_all(IKSolver(robot, IKConfig(posture_cost=1e-3)), targets)
    assert pos.max() < 1e-4, pos.max()
    assert rot.max() < 0.01


def test_the_far_corners_are_out_of_reach_at_prepick_height():
    """(0.75, +-0.5) is 0.90 m out: tool down, the UR5e reaches it up to z ~ 0.14 m only."""
    ik = IKSolver(ur5e(), IKConfig(posture_cost=1e-3))
    pos, _ = solve_all(ik, [np.array([0.75, 0.5, 0.12]), np.array([0.75, -0.5, 0.35])])
    assert pos[0] < 1e-3
    assert pos[1] > 0.05


@pytest.fixture()
def arm_scene():
    spec = tabletop(TabletopConfig(timestep_s=0.002))
    robot = ur5e()
    attach_robot(spec, robot)
    model = spec.compile()
    data = mujoco.MjData(model)
    arm = ArmBinding(robot, model)
    arm.set_joints(data, HOME_QPOS)
    mujoco.mj_forward(model, data)
    return robot, model, data, arm


def test_the_servos_hold_home_without_drift(arm_scene):
    _, model, data, arm = arm_scene
    start = arm.effector_xyz(data)
    mujoco.mj_step(model, data, 500)
    assert np.linalg.norm(arm.effector_xyz(data) - start) < 2e-4


def test_the_tool_tracks_a_moving_target_within_a_few_mm(arm_scene):
    """0.1 m/s along y at z = 0.1; one IK solve per 20 Hz step, targets ramped over the step."""
    robot, model, data, arm = arm_scene
    ik = IKSolver(robot)
    target = np.array([0.45, -0.3, 0.1])
    q = ik.converge(target, TOOL_DOWN_QUAT)
    arm.set_joints(data, q)
    mujoco.mj_forward(model, data)
    errors = []
    for _ in range(120):
        target = target + np.array([0.0, 0.005, 0.0])
        start = data.ctrl[arm.actuator_ids].copy()
        q = ik.solve(target, TOOL_DOWN_QUAT, 0.05)
        for i in range(1, 26):
            data.ctrl[arm.actuator_ids] = start + (q - start) * (i / 25)
            mujoco.mj_step(model, data)
        errors.append(np.linalg.norm(arm.effector_xyz(data) - target))
    errors = np.array(errors)
    assert errors.mean() < 3e-3 and errors.max() < 4e-3, (errors.mean(), errors.max())


def test_a_missing_menagerie_model_is_reported(monkeypatch, tmp_path):
    monkeypatch.setenv(MENAGERIE_ENV, str(tmp_path))
    with pytest.raises(FileNotFoundError, match="ur5e.xml"):
        ur5e()


def test_the_menagerie_model_matches_ours(monkeypatch):
    """Runs only where SANDBOX_UR5E_MENAGERIE names a menagerie universal_robots_ur5e folder."""
    folder = MENAGERIE_FOLDER
    if not folder:
        pytest.skip(f"{MENAGERIE_ENV} is not set")
    ours = ur5e().ik_model
    monkeypatch.setenv(MENAGERIE_ENV, folder)
    robot = ur5e()
    assert robot.joints == MENAGERIE_JOINTS
    theirs = robot.ik_model
    rng = np.random.default_rng(0)
    for q in [HOME_QPOS, *rng.uniform(-3, 3, (5, 6))]:
        poses = []
        for model in (ours, theirs):
            data = mujoco.MjData(model)
            data.qpos[:] = q
            mujoco.mj_forward(model, data)
            site = model.site("suction_tip").id
            poses.append((data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()))
        assert np.linalg.norm(poses[0][0] - poses[1][0]) < 2e-3
        np.testing.assert_allclose(poses[0][1], poses[1][1], atol=1e-6)
    # Attached to a scene it is driven by joint name like ours.
    spec = tabletop(TabletopConfig())
    attach_robot(spec, robot)
    ArmBinding(robot, spec.compile())
    assert ur5e_module.menagerie_folder() == Path(folder)
