"""CLIPort's pick-and-place primitive on a suction arm, every motion tracked through mink IK.

One action is a pick position and a place position (the 6-D position-only action; a 7th value,
when the primitive is built with ``place_yaw=True``, turns the tool about z for the place).
The primitive, after ``cliport/tasks/primitives.py``:

1. move above the pick point (``approach_height_m`` over it, the original's 0.32 m);
2. descend until the cup touches something, turn suction on (welds only what it touches);
3. lift back; if nothing is held, the grasp failed and the step ends there;
4. move above the place point, descend until the held object touches something, release;
5. retreat up, then let the scene settle (free bodies slower than 5 mm/s, at most 1 s).

Positions are of the suction tip (the site ``effector_site``): pick z is the top of what to
pick, place z where that top should end up. A z only says where the fast part of a descent
ends (as in the original, contact decides the real height). Motions are straight lines of the tool target at a fixed speed; each
IK tick solves one mink QP and ramps the joint setpoints onto the position actuators. Video
frames are requested at ``frame_hz`` of simulated time through ``on_frame``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import gymnasium as gym
import mujoco
import numpy as np

from sandbox.control import ArmBinding, IKConfig, IKSolver
from sandbox.robots.robot import RobotDescription
from sandbox.suction import Suction


@dataclass(frozen=True)
class PickPlaceConfig:
    low: tuple[float, float, float] = (0.25, -0.5, 0.0)
    high: tuple[float, float, float] = (0.75, 0.5, 0.28)
    approach_height_m: float = 0.32
    travel_speed_m_s: float = 1.5
    fast_descent_speed_m_s: float = 0.8
    contact_speed_m_s: float = 0.15
    slow_zone_m: float = 0.03       # descend slowly from this far above the action's z
    max_below_target_m: float = 0.06  # give up a descent this far below the action's z
    ik_tick_s: float = 0.01
    frame_hz: float = 20.0
    settle_speed_m_s: float = 5e-3
    settle_max_s: float = 1.0
    place_yaw: bool = False


@dataclass
class PickPlaceResult:
    grasped: str | None = None
    placed: bool = False
    sim_time_s: float = 0.0


class PickPlaceController:
    """Turns ``[pick_xyz, place_xyz(, place_yaw)]`` into a suction pick-and-place."""

    position_slices = (slice(0, 2), slice(3, 5))   # the (x, y) of pick and place in an action

    def __init__(self, robot: RobotDescription, model: mujoco.MjModel, suction: Suction,
                 tool_quat_wxyz: np.ndarray, free_bodies: list[str],
                 cfg: PickPlaceConfig = PickPlaceConfig(),
                 ik: IKConfig = IKConfig(posture_cost=1e-3, iterations=1)) -> None:
        self.cfg = cfg
        self.robot = robot
        self.ik = IKSolver(robot, ik)
        self.arm = ArmBinding(robot, model)
        self.suction = suction
        self.tool_quat = np.asarray(tool_quat_wxyz, dtype=float)
        self.substeps = max(1, int(round(cfg.ik_tick_s / model.opt.timestep)))
        self.free_dofs = np.concatenate([
            np.arange(model.jnt_dofadr[j], model.jnt_dofadr[j] + 3)
            for j in (model.body(b).jntadr[0] for b in free_bodies)
        ]) if free_bodies else np.zeros(0, dtype=int)
        low, high = np.array(cfg.low), np.array(cfg.high)
        n = 7 if cfg.place_yaw else 6
        lo = np.concatenate([low, low, [-np.pi]])[:n]
        hi = np.concatenate([high, high, [np.pi]])[:n]
        self.action_space = gym.spaces.Box(lo.astype(np.float32), hi.astype(np.float32),
                                           dtype=np.float32)
        self.frame_hz = cfg.frame_hz
        self.target = np.zeros(3)
        self.last = PickPlaceResult()
        self._next_frame_t = 0.0

    # -- setup ---------------------------------------------------------------------------------
    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Arm at its home pose, suction off, setpoints holding it there."""
        self.suction.reset(data)
        self.ik.set_q(self.robot.home_qpos)
        self.arm.set_joints(data, self.robot.home_qpos)
        mujoco.mj_forward(model, data)
        self.target = self.arm.effector_xyz(data)
        self.last = PickPlaceResult()

    def snapshot(self) -> dict:
        """The controller's own state (setpoint, IK configuration, suction, last result), for
        ``restore`` into the same task's env reset with the same seed."""
        return {"target": self.target.copy(), "ik_q": self.ik.q, "last": self.last,
                "next_frame_t": self._next_frame_t, "suction": self.suction.snapshot()}

    def restore(self, snap: dict) -> None:
        self.target = np.asarray(snap["target"], dtype=float).copy()
        self.ik.set_q(snap["ik_q"])
        self.last = snap["last"]
        self._next_frame_t = float(snap["next_frame_t"])
        self.suction.restore(snap["suction"])

    def validate(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape} "
                             f"(pick xyz, place xyz{', place yaw' if self.cfg.place_yaw else ''}),"
                             f" got {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        return np.clip(a, self.action_space.low, self.action_space.high)

    # -- motion --------------------------------------------------------------------------------
    def _tick(self, model, data, quat, on_frame) -> None:
        q = self.ik.solve(self.target, quat, self.cfg.ik_tick_s)
        self.arm.drive(model, data, q, self.substeps, self.substeps)
        if on_frame is not None and data.time >= self._next_frame_t:
            on_frame()
            self._next_frame_t = data.time + 1.0 / self.cfg.frame_hz

    def _move(self, model, data, goal: np.ndarray, speed: float, quat, on_frame,
              stop: Callable[[mujoco.MjData], bool] | None = None) -> bool:
        """Move the tool target in a straight line to ``goal``; True if ``stop`` fired."""
        start = self.target.copy()
        n = max(1, int(np.ceil(np.linalg.norm(goal - start) / (speed * self.cfg.ik_tick_s))))
        for k in range(1, n + 1):
            self.target = start + (goal - start) * (k / n)
            self._tick(model, data, quat, on_frame)
            if stop is not None and stop(data):
                return True
        return False

    def _hold(self, model, data, quat, on_frame, seconds: float) -> None:
        for _ in range(max(1, int(round(seconds / self.cfg.ik_tick_s)))):
            self._tick(model, data, quat, on_frame)

    def _descend(self, model, data, xy, z_goal, quat, on_frame, stop) -> bool:
        """Fast down to just above ``z_goal``, then slowly until ``stop`` (contact)."""
        cfg = self.cfg
        top = np.array([xy[0], xy[1], z_goal + cfg.slow_zone_m])
        if top[2] < self.target[2] and self._move(model, data, top, cfg.fast_descent_speed_m_s,
                                                 quat, on_frame, stop):
            return True
        bottom = np.array([xy[0], xy[1], max(0.0, z_goal - cfg.max_below_target_m)])
        return self._move(model, data, bottom, cfg.contact_speed_m_s, quat, on_frame, stop)

    def _settle(self, model, data, quat, on_frame) -> None:
        for _ in range(max(1, int(round(self.cfg.settle_max_s / self.cfg.ik_tick_s)))):
            self._tick(model, data, quat, on_frame)
            if len(self.free_dofs) == 0 or np.all(
                    np.abs(data.qvel[self.free_dofs]) < self.cfg.settle_speed_m_s):
                break

    def step(self, model: mujoco.MjModel, data: mujoco.MjData, action,
             on_frame: Callable[[], None] | None = None) -> None:
        a = self.validate(action)
        cfg = self.cfg
        pick, place = a[:3], a[3:6]
        place_quat = self.tool_quat
        if cfg.place_yaw:
            half = a[6] / 2
            rz = np.array([np.cos(half), 0.0, 0.0, np.sin(half)])
            place_quat = np.empty(4)
            mujoco.mju_mulQuat(place_quat, rz, self.tool_quat)
        t0 = data.time
        self._next_frame_t = data.time + 1.0 / cfg.frame_hz
        result = PickPlaceResult()
        up = cfg.approach_height_m
        self._move(model, data, pick + [0, 0, up], cfg.travel_speed_m_s, self.tool_quat, on_frame)
        self._descend(model, data, pick[:2], pick[2], self.tool_quat, on_frame,
                      self.suction.cup_in_contact)
        if self.suction.activate(data):
            result.grasped = self.suction.held
        self._move(model, data, pick + [0, 0, up], cfg.travel_speed_m_s, self.tool_quat, on_frame)
        if result.grasped is None or self.suction.held is None:
            self.suction.release(data)  # failed grasp: nothing held, back above the pick point
        else:
            self._move(model, data, place + [0, 0, up], cfg.travel_speed_m_s, place_quat,
                       on_frame)
            self._descend(model, data, place[:2], place[2], place_quat, on_frame,
                          self.suction.held_object_in_contact)
            self.suction.release(data)
            result.placed = True
            self._move(model, data, place + [0, 0, up], cfg.travel_speed_m_s, place_quat,
                       on_frame)
        self._settle(model, data, place_quat, on_frame)
        result.sim_time_s = data.time - t0
        self.last = result

    def effector_xyz(self, data: mujoco.MjData) -> np.ndarray:
        return self.arm.effector_xyz(data)
