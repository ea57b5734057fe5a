"""Success and progress of put-block-in-bowl (``Task.reward`` / ``is_match``, reference §4.2).

A target block is "in" when the xy distance (z ignored) from its centre to the target point
of **any** target bowl is below ``POS_EPS``; several blocks may share one bowl, and distractor
bowls never count (pass only target bowls). Our bowl's target point is its body origin, the
centre of the bowl; the original's is a link origin ~2.7 cm off the visual centre
(quirk 1, see ``objects``). Rotation is not checked (symmetry 0 in the original).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["POS_EPS", "SUCCESS_TOL", "blocks_in_bowls", "goal_distance", "progress", "success"]

POS_EPS = 0.05  # m, the task's pos_eps (the base class default is 0.01)
SUCCESS_TOL = 0.01  # goal met when |1 - reward| < SUCCESS_TOL

XY = Sequence[float] | np.ndarray


def _xy(p: XY) -> np.ndarray:
    a = np.asarray(p, dtype=float).reshape(-1)
    if a.size < 2:
        raise ValueError(f"a position needs at least x and y, got {p!r}")
    return a[:2]


def blocks_in_bowls(block_xy: Mapping[str, XY], bowl_xy: Mapping[str, XY]) -> dict[str, bool]:
    """For each target block: is it within ``POS_EPS`` (xy, strict) of any target bowl?

    Values may be xy or xyz; z is ignored. With no bowls every block is out.
    """
    bowls = [_xy(p) for p in bowl_xy.values()]
    return {name: any(float(np.linalg.norm(_xy(p) - b)) < POS_EPS for b in bowls)
            for name, p in block_xy.items()}


def goal_distance(block_xy: Mapping[str, XY], bowl_xy: Mapping[str, XY]) -> float:
    """The farthest target block's xy distance (m) from its nearest target bowl: success is
    this under ``POS_EPS``."""
    if not block_xy or not bowl_xy:
        raise ValueError("goal_distance needs at least one target block and one target bowl")
    bowls = [_xy(p) for p in bowl_xy.values()]
    return max(min(float(np.linalg.norm(_xy(p) - b)) for b in bowls) for p in block_xy.values())


def progress(block_xy: Mapping[str, XY], bowl_xy: Mapping[str, XY]) -> float:
    """Fraction of target blocks in a target bowl: the original's cumulative reward in [0, 1]."""
    if not block_xy:
        raise ValueError("progress needs at least one target block")
    inside = blocks_in_bowls(block_xy, bowl_xy)
    return sum(inside.values()) / len(inside)


def success(block_xy: Mapping[str, XY], bowl_xy: Mapping[str, XY]) -> bool:
    """All target blocks in: the original's ``|1 - reward| < 0.01``."""
    return abs(1.0 - progress(block_xy, bowl_xy)) < SUCCESS_TOL
