"""The privileged board state that rewards and the oracle read: plain numbers, no simulator."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class BoardState:
    """Block poses on the table plus the effector, all in world metres / radians.

    ``block_xy`` and ``block_yaw`` hold only the blocks on the table, keyed by block name
    (``"red_moon"``); the position is the block's mesh origin, as in the original.
    """

    block_xy: dict[str, np.ndarray]
    block_yaw: dict[str, float] = field(default_factory=dict)
    effector_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    effector_target_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def blocks_on_table(self) -> list[str]:
        return list(self.block_xy)

    def xy(self, block: str) -> np.ndarray:
        return np.asarray(self.block_xy[block], dtype=float)
