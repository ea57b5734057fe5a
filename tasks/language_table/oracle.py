"""A fast closed-loop pushing oracle for every LanguageTable family.

Each step it re-plans from the privileged board state, like the original's
``ObstacleOrientedPushOracleBoard2dRRT``, but with geometric planning instead of RRT*:

1. Block path: the next waypoint of the push block toward the goal, detouring around
   the other blocks (circles); blocks the task protects (b2bR's anchor, separate's group)
   get a wider berth.
2. Contact point: behind the block on the far side from the waypoint, at the block's
   support distance along the push direction plus the pusher radius.
3. If the pusher sits on the push line behind the block it pushes (speed capped, slowing
   near the goal); otherwise it travels to a staging point behind the block along a path
   that goes around every block.
For separate_blocks it picks the push direction nearest "away from the group" whose
staging point is free. Actions are deltas on the effector target, as the env expects.

Speed (``speed``): ``fast``, the default, travels at 0.05 a step and pushes at up to 0.03,
slowing within 6 cm of the goal (Block-4 b2b: 18 steps an episode); ``original`` keeps the
original oracle's caps (``push_oracle_rrt_slowdown.py``): 0.03 a step in free space, 0.035
otherwise, and, outside free space, the cap times its slowdown table on the block's distance to
its current subgoal. The original's block subgoals are RRT* nodes about one RRT step (0.05)
apart, so here that distance is the distance to the goal capped at 0.05. ``slow`` is ``fast``
at a quarter of its caps (0.0125 a step, pushes at up to 0.0075): Block-4 b2b in 48 steps, nearer
the 76 the original's RRT* oracle spends on Block-8 b2b (with its detours and re-orienting), so a
9-action plan covers a share of an episode closer to the one in the paper's data.

Clearance (``clearance``, metres): how far the pusher's edge keeps from the edge of a block's
bounding circle while it travels around it, 0.01 by default. A wider one (up to 0.05) makes
wider detours, and the staging point moves back by as much, so a learner that copies the
approach a little off still passes the block instead of knocking it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sandbox.agent import Agent
from tasks.language_table import board
from tasks.language_table.blocks import footprint_polygon
from tasks.language_table.path_planning import Circle, GridPlanner, next_waypoint, rotate2, unit
from tasks.language_table.rewards import SEPARATE_MAGNITUDE
from tasks.language_table.state import BoardState

PUSHER_RADIUS_M = 0.0127
FREE_SPEED_M = 0.05      # per 10 Hz step in free space (0.5 m/s)
PUSH_SPEED_M = 0.03      # per step while pushing (0.3 m/s), slowed near the goal
MIN_PUSH_SPEED_M = 0.008
LUNGE_M = 0.01           # the most a step closing on the block may exceed the push speed by
STAGING_GAP_M = 0.03     # how far behind the contact point the pusher lines up
EFFECTOR_MARGIN_M = 0.01   # the default clearance
MAX_CLEARANCE_M = 0.05
BLOCK_MARGIN_M = 0.012
PROTECT_MARGIN_M = 0.02
# Keep block waypoints this far inside the effector workspace so the pusher can still get
# behind the block; goals outside (b2abs corners, the top edge) are reached via their radius.
REACH_MARGIN_M = 0.045
B2B_STANDOFF_M = 0.03
B2B_STALL_STEPS = 15
B2BR_OVERSHOOT_M = 0.02


@dataclass(frozen=True)
class Speed:
    """Per-step (10 Hz) caps of one speed profile; see the module doc."""

    free: float                 # travel to the staging point
    push: float                 # the cap while pushing, before slowing near the goal
    original_slowdown: bool     # the original's table (else 0.5 x distance, >= min_push)
    min_push: float = MIN_PUSH_SPEED_M
    stall_steps: int = B2B_STALL_STEPS   # b2b: steps without the gap closing that count as a stall
    lunge: float = LUNGE_M      # how much faster than the push the pusher may close on the block


SPEEDS = {"fast": Speed(free=FREE_SPEED_M, push=PUSH_SPEED_M, original_slowdown=False),
          "original": Speed(free=0.03, push=0.035, original_slowdown=True),
          "slow": Speed(free=FREE_SPEED_M / 4, push=PUSH_SPEED_M / 4, original_slowdown=False,
                        min_push=MIN_PUSH_SPEED_M / 4, stall_steps=4 * B2B_STALL_STEPS,
                        lunge=LUNGE_M / 4)}
# The original's ``_maybe_slowdown``: below each distance, the cap times its factor.
ORIGINAL_SLOWDOWN = ((0.02, 0.2), (0.04, 0.3), (0.06, 0.4), (0.08, 0.5), (0.1, 0.6))
ORIGINAL_SUBGOAL_SPACING_M = 0.05


def push_speed(speed: Speed, remaining: float) -> float:
    """The push cap with the block ``remaining`` from its goal."""
    if not speed.original_slowdown:
        return float(np.clip(0.5 * remaining, speed.min_push, speed.push))
    dist = min(remaining, ORIGINAL_SUBGOAL_SPACING_M)
    return speed.push * next((f for d, f in ORIGINAL_SLOWDOWN if dist < d), 1.0)


def _clearance(value: float | str) -> float:
    """The ``clearance`` option as metres in [0, MAX_CLEARANCE_M]; anything else is an error."""
    try:
        metres = float(value)
    except (TypeError, ValueError):
        metres = float("nan")
    if not 0.0 <= metres <= MAX_CLEARANCE_M:
        raise ValueError(f"oracle clearance must be a number of metres in [0, {MAX_CLEARANCE_M}] "
                         f"(default {EFFECTOR_MARGIN_M}), got {value!r}")
    return metres


def clamp_reachable(xy: np.ndarray) -> np.ndarray:
    return np.array([
        np.clip(xy[0], board.X_MIN + REACH_MARGIN_M, board.X_MAX - REACH_MARGIN_M),
        np.clip(xy[1], board.Y_MIN + REACH_MARGIN_M, board.Y_MAX - REACH_MARGIN_M),
    ])


def _rotated(poly: np.ndarray, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return poly @ np.array([[c, s], [-s, c]])


def support(block: str, yaw: float, direction: np.ndarray) -> float:
    """How far the block's footprint reaches from its origin along ``direction``."""
    return float(np.max(_rotated(footprint_polygon(block), yaw) @ unit(direction)))


def bounding_radius(block: str) -> float:
    return float(np.max(np.linalg.norm(footprint_polygon(block), axis=1)))


class PushOracle(Agent):
    """Scripted expert: ``act(obs)`` returns the next 2-D effector-target delta."""

    def __init__(self, env, seed: int = 0, speed: str = "fast",
                 clearance: float | str = EFFECTOR_MARGIN_M) -> None:
        if speed not in SPEEDS:
            raise ValueError(f"oracle speed must be one of {', '.join(SPEEDS)}, got {speed!r}")
        self.clearance = _clearance(clearance)
        # The staging point backs off with the clearance, so it stays outside the block's circle.
        self.staging_gap = STAGING_GAP_M + self.clearance - EFFECTOR_MARGIN_M
        self.env = env.unwrapped
        self.task = self.env.task
        self.seed = seed
        self.speed = SPEEDS[speed]
        self.planner = GridPlanner((board.X_MIN, board.X_MAX), (board.Y_MIN, board.Y_MAX))
        self.reset({}, {})

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        """Forget the episode's memory: separate's push direction, b2b's stall detector."""
        self._separate_dir: np.ndarray | None = None
        self._gaps: list[float] = []
        self._swing = 0.0

    # -- helpers -----------------------------------------------------------------------------
    def _state(self) -> BoardState:
        return self.task.board_state(self.env.data)

    def _protected(self) -> set[str]:
        reward = self.task.reward
        if reward.family == "block2block_relative_location":
            return {reward.target_block}
        if reward.family == "separate_blocks":
            return set(reward.avoid_blocks)
        return set()

    def _effector_obstacles(self, state: BoardState, protected: set[str]) -> list[Circle]:
        out = []
        for b in state.blocks_on_table:
            margin = max(PROTECT_MARGIN_M, self.clearance) if b in protected else self.clearance
            out.append((state.xy(b), bounding_radius(b) + PUSHER_RADIUS_M + margin))
        return out

    def _move_to(self, state: BoardState, point: np.ndarray, obstacles: list[Circle],
                 speed: float) -> np.ndarray:
        here = state.effector_target_xy
        via = self.planner.next_point(here, point, obstacles)
        step = via - here
        n = float(np.linalg.norm(step))
        return step if n <= speed else step / n * speed

    def _push_goal(self, state: BoardState, block: str, goal_xy: np.ndarray) -> np.ndarray:
        family = self.task.reward.family
        if family == "separate_blocks":
            return self._separate_goal(state, block)
        if family == "block2block":
            return self._block2block_goal(state, block, goal_xy)
        if family == "block2block_relative_location":
            # Success holds within 0.04 of B + [0.5, 1.1] x offset; aim past the far end so the
            # block path can keep clear of B (diagonal offsets are only 0.057 m long).
            anchor = state.xy(self.task.reward.target_block)
            offset = goal_xy - anchor
            return anchor + unit(offset) * (1.1 * float(np.linalg.norm(offset)) + B2BR_OVERSHOOT_M)
        return goal_xy

    def _block2block_goal(self, state: BoardState, block: str, target_xy: np.ndarray) -> np.ndarray:
        """Aim just short of the target block's centre: the blocks touch (< 0.05 apart) without
        the start block shoving the target across the board. Two long faces can touch at more
        than 0.05 (a moon end-on to a cube); when the gap stops closing, swing the approach
        around the target block so the start block turns and slides to a narrower contact."""
        gap = float(np.linalg.norm(state.xy(block) - target_xy))
        self._gaps.append(gap)
        stall = self.speed.stall_steps
        if len(self._gaps) > stall and gap < 0.07 and self._gaps[-stall - 1] - gap < 0.002:
            self._swing = -self._swing if self._swing else np.radians(60.0)
            self._gaps.clear()
        away = unit(state.xy(block) - target_xy)
        return target_xy + rotate2(away, self._swing) * B2B_STANDOFF_M

    def _separate_goal(self, state: BoardState, block: str) -> np.ndarray:
        """Push along a free direction until the block is 0.1 m from the group's centroid."""
        avoid = self.task.reward.avoid_blocks
        centroid = np.mean([state.xy(b) for b in avoid], axis=0)
        p = state.xy(block)
        if self._separate_dir is None:
            away = unit(p - centroid)
            others = [b for b in state.blocks_on_table if b != block]
            best = away
            for delta in np.radians([0, 25, -25, 50, -50, 75, -75, 100, -100]):
                c, s = np.cos(delta), np.sin(delta)
                u = np.array([c * away[0] - s * away[1], s * away[0] + c * away[1]])
                reach = support(block, state.block_yaw[block], -u) + PUSHER_RADIUS_M
                staging = p - u * (reach + self.staging_gap)
                if all(np.linalg.norm(staging - state.xy(o)) > bounding_radius(o) + PUSHER_RADIUS_M
                       + 0.004 for o in others):
                    best = u
                    break
            self._separate_dir = best
        u = self._separate_dir
        # Solve |p + t u - centroid| = magnitude for the forward root t.
        rel = p - centroid
        b = float(np.dot(rel, u))
        disc = b * b - (float(np.dot(rel, rel)) - SEPARATE_MAGNITUDE ** 2)
        t = -b + np.sqrt(max(disc, 0.0))
        return p + max(t, 0.0) * u

    # -- policy ------------------------------------------------------------------------------
    def act(self, obs: dict[str, Any]) -> np.ndarray:
        state = self._state()
        goal = self.task.reward.goal(state)
        protected = self._protected()
        if goal.kind == "point":
            block_xy = goal.target_xy
            approach = block_xy + unit(state.effector_target_xy - block_xy) * 0.02
            others = [c for c in self._effector_obstacles(state, set())
                      if np.linalg.norm(c[0] - block_xy) > 1e-6]
            return self._move_to(state, approach, others, self.speed.free).astype(np.float32)

        block = goal.block
        p, yaw = state.xy(block), state.block_yaw[block]
        goal_xy = clamp_reachable(self._push_goal(state, block, goal.target_xy))
        r_push = bounding_radius(block)
        block_obstacles = []
        for o in state.blocks_on_table:
            if o == block:
                continue
            margin = PROTECT_MARGIN_M if o in protected else BLOCK_MARGIN_M
            block_obstacles.append((state.xy(o), r_push + bounding_radius(o) + margin))
        waypoint = clamp_reachable(next_waypoint(p, goal_xy, block_obstacles))
        d = unit(waypoint - p)
        reach = support(block, yaw, -d) + PUSHER_RADIUS_M
        contact = p - d * reach
        e = state.effector_xy
        rel = e - p
        along = float(np.dot(rel, d))
        lateral = float(np.linalg.norm(rel - along * d))
        behind = -(reach + self.staging_gap + 0.012) < along < -(reach - 0.012)
        if behind and lateral < 0.012:
            remaining = float(np.linalg.norm(goal_xy - p))
            speed = push_speed(self.speed, remaining)
            step = contact + d * speed - state.effector_target_xy
            n = float(np.linalg.norm(step))
            limit = speed + self.speed.lunge  # never lunge into the block much faster than the push
            return (step if n <= limit else step / n * limit).astype(np.float32)
        staging = p - d * (reach + self.staging_gap)
        obstacles = self._effector_obstacles(state, protected)
        return self._move_to(state, staging, obstacles, self.speed.free).astype(np.float32)
