"""End-effector control: mink IK turns effector targets into joint targets for the actuators.

Only this module touches joints. Agents speak end-effector targets; ``PlanarPushController``
implements LanguageTable's action (a 2-D delta on the effector target, clipped to a workspace,
at a fixed height and downward orientation), then one IK solve per control step and the
physics substeps with the joint targets on the position actuators.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import mink
import mujoco
import numpy as np

from sandbox.robots.robot import RobotDescription


@dataclass(frozen=True)
class IKConfig:
    position_cost: float = 1.0
    orientation_cost: float = 1.0
    posture_cost: float = 1e-2
    lm_damping: float = 1e-3
    damping: float = 1e-3
    velocity_limit_rad_s: float = 2 * np.pi
    solver: str = "daqp"
    iterations: int = 3


class IKSolver:
    """Differential IK on an arm-only model (mink FrameTask + PostureTask, limits, daqp)."""

    def __init__(self, robot: RobotDescription, cfg: IKConfig = IKConfig()) -> None:
        self.cfg = cfg
        self.model = robot.ik_model
        self.site = robot.effector_site
        self.configuration = mink.Configuration(self.model, robot.home_qpos.copy())
        self.frame_task = mink.FrameTask(
            self.site,
            "site",
            position_cost=cfg.position_cost,
            orientation_cost=cfg.orientation_cost,
            lm_damping=cfg.lm_damping,
        )
        self.posture_task = mink.PostureTask(self.model, cost=cfg.posture_cost)
        self.posture_task.set_target(robot.home_qpos.copy())
        self.limits = [
            mink.ConfigurationLimit(self.model),
            mink.VelocityLimit(
                self.model, {j: cfg.velocity_limit_rad_s for j in robot.joints}
            ),
        ]

    @property
    def q(self) -> np.ndarray:
        return self.configuration.q.copy()

    def set_q(self, q: np.ndarray) -> None:
        self.configuration.update(np.asarray(q, dtype=float))

    def effector_pose(self) -> mink.SE3:
        return self.configuration.get_transform_frame_to_world(self.site, "site")

    def solve(self, pos: np.ndarray, quat_wxyz: np.ndarray, dt: float) -> np.ndarray:
        """Move the IK configuration toward the target pose within ``dt`` of joint motion."""
        target = mink.SE3.from_rotation_and_translation(mink.SO3(np.asarray(quat_wxyz)), pos)
        self.frame_task.set_target(target)
        step = dt / self.cfg.iterations
        for _ in range(self.cfg.iterations):
            v = mink.solve_ik(
                self.configuration,
                [self.frame_task, self.posture_task],
                step,
                self.cfg.solver,
                damping=self.cfg.damping,
                limits=self.limits,
            )
            self.configuration.integrate_inplace(v, step)
        return self.q

    def converge(self, pos: np.ndarray, quat_wxyz: np.ndarray, tol_m: float = 1e-3,
                 max_iters: int = 100) -> np.ndarray:
        """Solve until the error is below ``tol_m`` and stops improving (used at reset)."""
        previous = np.inf
        for _ in range(max_iters):
            self.solve(pos, quat_wxyz, 0.05)
            error = float(np.linalg.norm(self.effector_pose().translation() - pos))
            if error < tol_m and previous - error < 1e-6:
                break
            previous = error
        return self.q


class ArmBinding:
    """Index maps from the arm's joints and actuators to a compiled scene model."""

    def __init__(self, robot: RobotDescription, model: mujoco.MjModel) -> None:
        self.qpos_adr = np.array(
            [model.joint(robot.scene_name(j)).qposadr[0] for j in robot.joints]
        )
        self.dof_adr = np.array([model.joint(robot.scene_name(j)).dofadr[0] for j in robot.joints])
        self.actuator_ids = np.array(
            [model.actuator(robot.scene_name(j)).id for j in robot.joints]
        )
        self.site_id = model.site(robot.scene_name(robot.effector_site)).id

    def set_joints(self, data: mujoco.MjData, q: np.ndarray) -> None:
        """Teleport the arm to ``q`` at rest with its servos holding it there."""
        data.qpos[self.qpos_adr] = q
        data.qvel[self.dof_adr] = 0.0
        data.ctrl[self.actuator_ids] = q

    def effector_xyz(self, data: mujoco.MjData) -> np.ndarray:
        return data.site_xpos[self.site_id].copy()

    def drive(self, model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray,
              substeps: int, ramp_substeps: int) -> None:
        """Step physics ``substeps`` times, ramping the joint setpoints linearly from where they
        are to ``q`` over the first ``ramp_substeps`` and holding them after: the tool moves at
        about the commanded speed instead of jumping (a stepped setpoint makes stiff servos whip
        the tool through objects at several m/s)."""
        start = data.ctrl[self.actuator_ids].copy()
        ramp = min(max(1, ramp_substeps), substeps)
        for i in range(1, ramp + 1):
            data.ctrl[self.actuator_ids] = start + (q - start) * (i / ramp)
            mujoco.mj_step(model, data)
        if substeps > ramp:
            mujoco.mj_step(model, data, substeps - ramp)


@dataclass(frozen=True)
class PlanarWorkspace:
    """Where the effector target may go, and the plane it is held on."""

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    height_m: float
    max_delta_m: float = 0.1
    tool_quat_wxyz: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 0.0)

    def clip(self, xy: np.ndarray) -> np.ndarray:
        return np.array(
            [np.clip(xy[0], *self.x_range), np.clip(xy[1], *self.y_range)], dtype=float
        )


class PlanarPushController:
    """LanguageTable's action: ``target += delta``, clip to the workspace, IK, simulate.

    The action space is ``Box(-0.1, 0.1, (2,))``; out-of-range actions are clipped to it
    (the original only advertised the box), non-finite ones raise ``ValueError``.
    """

    def __init__(self, robot: RobotDescription, model: mujoco.MjModel,
                 workspace: PlanarWorkspace, control_hz: float = 10.0,
                 ik: IKConfig = IKConfig(), ramp_fraction: float = 0.6) -> None:
        if not 0.0 < ramp_fraction <= 1.0:
            raise ValueError(f"ramp_fraction must be in (0, 1], got {ramp_fraction}")
        self.ramp_fraction = ramp_fraction
        self.workspace = workspace
        self.ik = IKSolver(robot, ik)
        self.arm = ArmBinding(robot, model)
        self.control_dt = 1.0 / control_hz
        self.n_substeps = int(round(self.control_dt / model.opt.timestep))
        if abs(self.n_substeps * model.opt.timestep - self.control_dt) > 1e-9:
            raise ValueError(
                f"control period {self.control_dt} s is not a multiple of the physics "
                f"timestep {model.opt.timestep} s"
            )
        lim = workspace.max_delta_m
        self.action_space = gym.spaces.Box(-lim, lim, shape=(2,), dtype=np.float32)
        self.target_xy = np.zeros(2)
        self.target_offset: np.ndarray | None = None  # (x, y) m added to the tracked target
        self._quat = np.asarray(workspace.tool_quat_wxyz, dtype=float)

    def idle_action(self) -> np.ndarray:
        """The action that leaves the target where it is."""
        return np.zeros(2)

    def target_xyz(self) -> np.ndarray:
        return np.array([*self.target_xy, self.workspace.height_m])

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, start_xy: np.ndarray,
              home_qpos: np.ndarray) -> None:
        """Place the arm (IK converged from the home pose) with its effector over ``start_xy``."""
        self.target_xy = self.workspace.clip(np.asarray(start_xy, dtype=float))
        self.ik.set_q(home_qpos)
        q = self.ik.converge(self.target_xyz(), self._quat)
        self.arm.set_joints(data, q)
        mujoco.mj_forward(model, data)

    def validate(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        return np.clip(a, self.action_space.low, self.action_space.high)

    def step(self, model: mujoco.MjModel, data: mujoco.MjData, action,
             on_frame=None) -> None:
        """One 10 Hz step (one video frame per step: the env takes it after the step)."""
        delta = self.validate(action)
        self.target_xy = self.workspace.clip(self.target_xy + delta)
        target = self.target_xyz()
        if self.target_offset is not None:   # a perturbation (sandbox.perturb): a miscalibration
            target[:2] += self.target_offset
        q = self.ik.solve(target, self._quat, self.control_dt)
        # Ramp over the first part of the period, then hold: settled by the period's end.
        ramp = int(round(self.ramp_fraction * self.n_substeps))
        self.arm.drive(model, data, q, self.n_substeps, ramp)

    def effector_xyz(self, data: mujoco.MjData) -> np.ndarray:
        return self.arm.effector_xyz(data)

    def snapshot(self) -> dict[str, np.ndarray]:
        """The controller's own state (target and IK configuration), for ``restore``."""
        return {"target_xy": self.target_xy.copy(), "ik_q": self.ik.q}

    def restore(self, snap: dict[str, np.ndarray]) -> None:
        self.target_xy = np.asarray(snap["target_xy"], dtype=float).copy()
        self.ik.set_q(snap["ik_q"])
