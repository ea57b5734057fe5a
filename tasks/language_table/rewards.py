"""LanguageTable task families: reset (task choice + instruction), success test and oracle goal.

One class per family of ``language_table/environments/rewards/``, with the original
thresholds, retry caps and rng draw order. Rewards are sparse; ``success`` is the original's
``reward > 0`` with ``delay_reward_steps = 0``.

Deviations from the original, chosen on purpose:

* Every ``reset`` returns False (the original's ``task_info.FAILURE``) when the task is already
  solved at reset. The original does this only for block2absolutelocation and
  block2block_relative_location; for block2block, block2relativelocation and point2block the
  reset distance rules already make it impossible, so only separate_blocks changes.
* separate_blocks draws its group synonym, 3-block phrasing and template from the given rng,
  not the global ``np.random``; the dead ``'rest of the blocks'`` phrase is never produced.
  Its 100 futile out-of-bounds retries (the state never changes between them) are collapsed
  into one check with the same outcome.
* The rng is passed to ``reset`` instead of the constructor.
* block2block, block2block_relative_location and separate_blocks raise ``ValueError`` on a
  table with fewer than 2 blocks (the original crashes or fails forever there).

After ``reset`` returns False the reward holds no valid task; reset it again on a new layout.
Moving targets (block2block, block2block_relative_location, separate_blocks, point2block) are
recomputed in every ``success`` / ``goal`` call; ``info()`` reports the latest one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from tasks.language_table import instructions as lang
from tasks.language_table.board import X_MAX, X_MIN, Y_MAX, Y_MIN, target_inside_bounds
from tasks.language_table.state import BoardState

FAMILY_NAMES: dict[str, str] = dict(lang.FAMILY_NAMES)

# rewards/constants.py
TARGET_BLOCK_DISTANCE = 0.05
# Reset needs the two blocks (or block and effector target) at least this far apart.
RESET_MIN_DISTANCE = TARGET_BLOCK_DISTANCE + 0.01
RESET_MAX_ATTEMPTS = 10  # block2block / point2block: FAILURE after 11 rejected draws
RESET_MAX_TRIES = 100  # block2relativelocation / b2b-rel / separate: FAILURE after 101

# Direction signs: "up" is -x (toward the robot), "left" is -y.
_UP, _DOWN, _LEFT, _RIGHT = -1.0, 1.0, -1.0, 1.0
DIRECTION_SIGNS: dict[str, tuple[float, float]] = {
    "up": (_UP, 0.0),
    "down": (_DOWN, 0.0),
    "left": (0.0, _LEFT),
    "right": (0.0, _RIGHT),
    "diagonal_up_left": (_UP, _LEFT),
    "diagonal_up_right": (_UP, _RIGHT),
    "diagonal_down_left": (_DOWN, _LEFT),
    "diagonal_down_right": (_DOWN, _RIGHT),
}

# block2relativelocation: unit directions (diagonals normalised), fixed target.
B2R_DIRECTIONS: dict[str, np.ndarray] = {
    name: np.array(signs) / np.linalg.norm(signs) for name, signs in DIRECTION_SIGNS.items()
}
B2R_MAGNITUDES = {"near": 0.15, "far": 0.25}
B2R_TARGET_DISTANCE = 0.1

# block2absolutelocation: board locations, with x shifted by a 2.5 cm buffer.
_ABS_X_BUFFER = 0.025
_ABS_X_MIN = X_MIN - _ABS_X_BUFFER
_ABS_X_MAX = X_MAX - _ABS_X_BUFFER
_ABS_CENTER_X = (_ABS_X_MAX - _ABS_X_MIN) / 2.0 + _ABS_X_MIN
_ABS_CENTER_Y = (Y_MAX - Y_MIN) / 2.0 + Y_MIN
ABSOLUTE_LOCATIONS: dict[str, np.ndarray] = {
    "top": np.array([_ABS_X_MIN, _ABS_CENTER_Y]),
    "top_left": np.array([_ABS_X_MIN, Y_MIN]),
    "top_right": np.array([_ABS_X_MIN, Y_MAX]),
    "center": np.array([_ABS_CENTER_X, _ABS_CENTER_Y]),
    "center_left": np.array([_ABS_CENTER_X, Y_MIN]),
    "center_right": np.array([_ABS_CENTER_X, Y_MAX]),
    "bottom": np.array([_ABS_X_MAX, _ABS_CENTER_Y]),
    "bottom_left": np.array([_ABS_X_MAX, Y_MIN]),
    "bottom_right": np.array([_ABS_X_MAX, Y_MAX]),
}
B2ABS_TARGET_DISTANCE = 0.115
B2ABS_CENTER_TARGET_DISTANCE = 0.1

# block2block_relative_location: unnormalised offsets from B's current position.
B2BR_MAGNITUDE = 0.08
B2BR_MAGNITUDE_DIAG = 0.04
B2BR_DIRECTIONS: tuple[str, ...] = tuple(DIRECTION_SIGNS)  # unsorted order, as sampled
B2BR_TARGET_DISTANCE = 0.04
B2BR_DRAGGED_THRESHOLD = 0.05
B2BR_LINE_POINTS = 10

# separate_blocks
SEPARATE_JOINED_THRESHOLD = 0.08
SEPARATE_MAGNITUDE = 0.1
SEPARATE_TARGET_DISTANCE = 0.025


@dataclass
class Goal:
    """What the scripted oracle must do now: push ``block`` to ``target_xy`` (kind "push"), or
    move the effector to ``target_xy`` (kind "point", ``block`` None)."""

    block: str | None
    target_xy: np.ndarray
    kind: str


def _dist(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)))


def _xy_list(xy: np.ndarray | None) -> list[float] | None:
    return None if xy is None else [float(v) for v in xy]


class Reward(ABC):
    """One task family. ``reset`` picks the task and instruction; False means resample layout."""

    family: ClassVar[str]
    instruction: str

    def __init__(self) -> None:
        self.instruction = ""
        self._ready = False

    @abstractmethod
    def reset(self, state: BoardState, rng: np.random.Generator) -> bool: ...

    @abstractmethod
    def success(self, state: BoardState) -> bool: ...

    @abstractmethod
    def goal(self, state: BoardState) -> Goal: ...

    @abstractmethod
    def _task_info(self) -> dict:
        """The family's own JSON-serialisable fields (blocks, direction, target)."""

    def goal_distance(self, state: BoardState) -> float:
        """How far (m) the oracle's current goal is from done: the pushed block from its
        target, or for pointing the effector target from the block. Success is this distance
        under the family's threshold, except for block2block_relative_location (any of a
        line of points near the target) and its dragged-block rule."""
        goal = self.goal(state)
        here = state.xy(goal.block) if goal.kind == "push" else state.effector_target_xy
        return _dist(here, goal.target_xy)

    def info(self) -> dict:
        """JSON-serialisable description of the current task."""
        return {"family": self.family, "instruction": self.instruction, **self._task_info()}

    def _finish_reset(self, state: BoardState) -> bool:
        """Mark the task valid unless it is already solved (then it is a FAILURE)."""
        self._ready = True
        if self.success(state):
            self._ready = False
            return False
        return True

    def _check_ready(self) -> None:
        if not self._ready:
            raise RuntimeError(f"{type(self).__name__}: call reset() successfully first")


def _require_two(blocks: list[str], family: str) -> None:
    # A layout resample cannot fix this, so it is an error rather than a FAILURE.
    if len(blocks) < 2:
        raise ValueError(f"{family} needs at least 2 blocks on the table, got {blocks}")


def _sample_block(rng: np.random.Generator, blocks: list[str]) -> str:
    return str(rng.choice(blocks))


def _sample_pair(rng: np.random.Generator, blocks: list[str]) -> tuple[str, str]:
    a, b = rng.choice(blocks, 2, replace=False)
    return str(a), str(b)


class Block2Block(Reward):
    """Push one block next to another: success when the two are < 0.05 apart (either may move)."""

    family = "block2block"

    def __init__(self) -> None:
        super().__init__()
        self.start_block: str | None = None
        self.target_block: str | None = None
        self._target_xy: np.ndarray | None = None

    def reset(self, state: BoardState, rng: np.random.Generator) -> bool:
        self._ready = False
        blocks = state.blocks_on_table
        _require_two(blocks, self.family)
        for _ in range(RESET_MAX_ATTEMPTS + 1):
            start, target = _sample_pair(rng, blocks)
            if _dist(state.xy(start), state.xy(target)) >= RESET_MIN_DISTANCE:
                break
        else:
            return False
        self.start_block, self.target_block = start, target
        self._target_xy = state.xy(target)
        self.instruction = lang.sample_block2block(rng, start, target, blocks)
        return self._finish_reset(state)

    def success(self, state: BoardState) -> bool:
        self._check_ready()
        self._target_xy = state.xy(self.target_block)
        return _dist(state.xy(self.start_block), self._target_xy) < TARGET_BLOCK_DISTANCE

    def goal(self, state: BoardState) -> Goal:
        self._check_ready()
        self._target_xy = state.xy(self.target_block)
        return Goal(self.start_block, self._target_xy.copy(), "push")

    def _task_info(self) -> dict:
        return {
            "block": self.start_block,
            "target_block": self.target_block,
            "target_xy": _xy_list(self._target_xy),
        }


class Block2RelativeLocation(Reward):
    """Push a block 0.15 (near) or 0.25 (far) m in one of 8 directions; success within 0.1 of the
    target fixed at reset."""

    family = "block2relativelocation"

    def __init__(self) -> None:
        super().__init__()
        self.block: str | None = None
        self.direction: str | None = None
        self.distance_mode: str | None = None
        self.target_xy: np.ndarray | None = None

    def reset(self, state: BoardState, rng: np.random.Generator) -> bool:
        self._ready = False
        blocks = state.blocks_on_table
        directions = sorted(B2R_DIRECTIONS)
        modes = sorted(B2R_MAGNITUDES)
        for _ in range(RESET_MAX_TRIES + 1):
            block = _sample_block(rng, blocks)
            direction = str(rng.choice(directions))
            mode = str(rng.choice(modes))
            target = state.xy(block) + B2R_DIRECTIONS[direction] * B2R_MAGNITUDES[mode]
            if target_inside_bounds(target):
                break
        else:
            return False
        self.block, self.direction, self.distance_mode = block, direction, mode
        self.instruction = lang.sample_block2relativelocation(rng, block, direction, mode, blocks)
        self.target_xy = np.array(target, dtype=float)
        return self._finish_reset(state)

    def success(self, state: BoardState) -> bool:
        self._check_ready()
        return _dist(state.xy(self.block), self.target_xy) < B2R_TARGET_DISTANCE

    def goal(self, state: BoardState) -> Goal:
        self._check_ready()
        return Goal(self.block, self.target_xy.copy(), "push")

    def _task_info(self) -> dict:
        return {
            "block": self.block,
            "direction": self.direction,
            "distance_mode": self.distance_mode,
            "target_xy": _xy_list(self.target_xy),
        }


class Block2AbsoluteLocation(Reward):
    """Push a block to one of 9 board locations; success within 0.115 (0.1 for the centre)."""

    family = "block2absolutelocation"

    def __init__(self) -> None:
        super().__init__()
        self.block: str | None = None
        self.location: str | None = None
        self.target_xy: np.ndarray | None = None

    def reset(self, state: BoardState, rng: np.random.Generator) -> bool:
        self._ready = False
        blocks = state.blocks_on_table
        block = _sample_block(rng, blocks)
        location = str(rng.choice(sorted(ABSOLUTE_LOCATIONS)))
        self.block, self.location = block, location
        self.instruction = lang.sample_block2absolutelocation(rng, block, location, blocks)
        self.target_xy = ABSOLUTE_LOCATIONS[location].copy()
        return self._finish_reset(state)

    @property
    def threshold(self) -> float:
        return B2ABS_CENTER_TARGET_DISTANCE if self.location == "center" else B2ABS_TARGET_DISTANCE

    def success(self, state: BoardState) -> bool:
        self._check_ready()
        return _dist(state.xy(self.block), self.target_xy) < self.threshold

    def goal(self, state: BoardState) -> Goal:
        self._check_ready()
        return Goal(self.block, self.target_xy.copy(), "push")

    def _task_info(self) -> dict:
        return {
            "block": self.block,
            "location": self.location,
            "target_xy": _xy_list(self.target_xy),
        }


def b2br_offset(direction: str) -> np.ndarray:
    """Offset of the block2block_relative_location target from B: 0.08 cardinal, (±0.04, ±0.04)
    diagonal (not normalised)."""
    mag = B2BR_MAGNITUDE_DIAG if direction.startswith("diagonal") else B2BR_MAGNITUDE
    return np.array(DIRECTION_SIGNS[direction]) * np.array([mag, mag])


class Block2BlockRelativeLocation(Reward):
    """Push block A to a side of block B. Success: A within 0.04 of one of 10 points from
    B + 0.5·offset to B + 1.1·offset (B's current position), and B not dragged more than 0.05
    from its reset position."""

    family = "block2block_relative_location"

    def __init__(self) -> None:
        super().__init__()
        self.block: str | None = None
        self.target_block: str | None = None
        self.direction: str | None = None
        self.target_block_reset_xy: np.ndarray | None = None
        self._target_xy: np.ndarray | None = None

    def target_for(self, state: BoardState) -> np.ndarray:
        """B's current position plus the direction offset (moves with B)."""
        return state.xy(self.target_block) + b2br_offset(self.direction)

    def reset(self, state: BoardState, rng: np.random.Generator) -> bool:
        self._ready = False
        blocks = state.blocks_on_table
        _require_two(blocks, self.family)
        for _ in range(RESET_MAX_TRIES + 1):
            block, target_block = _sample_pair(rng, blocks)
            direction = str(rng.choice(list(B2BR_DIRECTIONS)))
            offset_target = state.xy(target_block) + b2br_offset(direction)
            if target_inside_bounds(offset_target):
                break
        else:
            return False
        self.block, self.target_block, self.direction = block, target_block, direction
        self.target_block_reset_xy = state.xy(target_block).copy()
        self._target_xy = offset_target
        self.instruction = lang.sample_block2block_relative_location(
            rng, block, target_block, direction, blocks
        )
        return self._finish_reset(state)

    def dragged(self, state: BoardState) -> bool:
        self._check_ready()
        moved = _dist(self.target_block_reset_xy, state.xy(self.target_block))
        return moved > B2BR_DRAGGED_THRESHOLD

    def success(self, state: BoardState) -> bool:
        self._check_ready()
        b_xy = state.xy(self.target_block)
        self._target_xy = self.target_for(state)
        diff = self._target_xy - b_xy
        points = b_xy + np.linspace(diff * 0.5, diff * 1.1, B2BR_LINE_POINTS)
        a_xy = state.xy(self.block)
        on_line = bool(np.any(np.linalg.norm(points - a_xy, axis=1) < B2BR_TARGET_DISTANCE))
        return on_line and not self.dragged(state)

    def goal(self, state: BoardState) -> Goal:
        self._check_ready()
        self._target_xy = self.target_for(state)
        return Goal(self.block, self._target_xy.copy(), "push")

    def _task_info(self) -> dict:
        return {
            "block": self.block,
            "target_block": self.target_block,
            "direction": self.direction,
            "target_block_reset_xy": _xy_list(self.target_block_reset_xy),
            "target_xy": _xy_list(self._target_xy),
        }


def blocks_to_separate(state: BoardState) -> tuple[str, list[str]]:
    """The push block (smallest mean distance to its neighbours < 0.08) and those neighbours,
    nearest first. The avoid list is empty when no two blocks are joined."""
    names = state.blocks_on_table
    best: tuple[float, str, list[str]] | None = None
    for name in names:
        xy = state.xy(name)
        near = sorted(
            ((other, _dist(xy, state.xy(other))) for other in names if other != name),
            key=lambda item: item[1],
        )
        near = [item for item in near if item[1] < SEPARATE_JOINED_THRESHOLD]
        mean = float(np.mean([d for _, d in near])) if near else np.inf
        if best is None or mean < best[0]:  # strict: first block wins ties, as a stable sort
            best = (mean, name, [other for other, _ in near])
    assert best is not None, "no blocks on the table"
    return best[1], best[2]


def separate_target(state: BoardState, block: str, avoid_blocks: list[str]) -> np.ndarray:
    """Centroid of the avoid blocks plus 0.1 m toward (and past) the push block."""
    centroid = np.mean([state.xy(b) for b in avoid_blocks], axis=0)
    away = state.xy(block) - centroid
    away = away / (np.linalg.norm(away) + np.finfo(np.float32).eps)
    return centroid + away * SEPARATE_MAGNITUDE


class SeparateBlocks(Reward):
    """Push the most crowded block away from its neighbours: success within 0.025 of a target
    0.1 m from their centroid, recomputed from the current positions on every call."""

    family = "separate_blocks"

    def __init__(self) -> None:
        super().__init__()
        self.block: str | None = None
        self.avoid_blocks: list[str] = []
        self._target_xy: np.ndarray | None = None

    def reset(self, state: BoardState, rng: np.random.Generator) -> bool:
        self._ready = False
        _require_two(state.blocks_on_table, self.family)
        block, avoid = blocks_to_separate(state)
        if not avoid:
            return False
        target = separate_target(state, block, avoid)
        if not target_inside_bounds(target):
            return False
        self.block, self.avoid_blocks, self._target_xy = block, avoid, target
        self.instruction = lang.sample_separate_blocks(rng, block, avoid, state.blocks_on_table)
        return self._finish_reset(state)

    def success(self, state: BoardState) -> bool:
        self._check_ready()
        self._target_xy = separate_target(state, self.block, self.avoid_blocks)
        return _dist(state.xy(self.block), self._target_xy) < SEPARATE_TARGET_DISTANCE

    def goal(self, state: BoardState) -> Goal:
        self._check_ready()
        self._target_xy = separate_target(state, self.block, self.avoid_blocks)
        return Goal(self.block, self._target_xy.copy(), "push")

    def _task_info(self) -> dict:
        return {
            "block": self.block,
            "avoid_blocks": list(self.avoid_blocks),
            "target_xy": _xy_list(self._target_xy),
        }


class Point2Block(Reward):
    """Move the effector to a block: success when the effector *target* is < 0.05 from it."""

    family = "point2block"

    def __init__(self) -> None:
        super().__init__()
        self.block: str | None = None
        self._target_xy: np.ndarray | None = None

    def reset(self, state: BoardState, rng: np.random.Generator) -> bool:
        self._ready = False
        blocks = state.blocks_on_table
        effector = np.asarray(state.effector_target_xy, dtype=float)
        for _ in range(RESET_MAX_ATTEMPTS + 1):
            block = _sample_block(rng, blocks)
            if _dist(state.xy(block), effector) >= RESET_MIN_DISTANCE:
                break
        else:
            return False
        self.block = block
        self._target_xy = state.xy(block)
        self.instruction = lang.sample_point2block(rng, block, blocks)
        return self._finish_reset(state)

    def success(self, state: BoardState) -> bool:
        self._check_ready()
        self._target_xy = state.xy(self.block)
        return _dist(self._target_xy, state.effector_target_xy) < TARGET_BLOCK_DISTANCE

    def goal(self, state: BoardState) -> Goal:
        self._check_ready()
        self._target_xy = state.xy(self.block)
        return Goal(None, self._target_xy.copy(), "point")

    def _task_info(self) -> dict:
        return {
            "block": self.block,
            "target_xy": _xy_list(self._target_xy),
        }


REWARDS: dict[str, type[Reward]] = {
    "b2b": Block2Block,
    "b2bR": Block2BlockRelativeLocation,
    "b2R": Block2RelativeLocation,
    "b2abs": Block2AbsoluteLocation,
    "separate": SeparateBlocks,
    "point": Point2Block,
}
