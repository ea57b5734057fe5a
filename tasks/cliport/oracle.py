"""CLIPort's scripted oracle for put-block-in-bowl, on the privileged state.

As ``Task.oracle`` in the original: blocks already within 0.05 m of a target bowl are matched
and removed with that bowl (``replace=False``); of the rest, the block farthest from its
nearest free target bowl is picked at its top centre and placed with its centre over that
bowl's centre (the position-only convention "bowl target + (pick - block centre)", which the
reference measured at 100% where dropping the yaw alone gave 90%).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sandbox.agent import Agent
from tasks.cliport.objects import BLOCK_SIZE_M, BOWL_FLOOR_M
from tasks.cliport.rewards import POS_EPS


class PutBlockInBowlOracle(Agent):
    def __init__(self, env, seed: int = 0) -> None:
        self.env = env.unwrapped
        self.task = self.env.task

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        pass

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        data, layout = self.env.data, self.task.layout
        blocks = [n for n, _, _ in layout.target_blocks]
        bowls = [n for n, _, _ in layout.target_bowls]
        pos = {n: data.xpos[self.task._body[n]].copy() for n in blocks + bowls}
        pending, free = list(blocks), list(bowls)
        for b in blocks:  # matched pairs leave the pool
            for bowl in free:
                if np.linalg.norm(pos[b][:2] - pos[bowl][:2]) < POS_EPS:
                    pending.remove(b)
                    free.remove(bowl)
                    break
        if not pending:
            pending = list(blocks)
        if not free:
            free = list(bowls)
        nearest = {b: min(free, key=lambda w: np.linalg.norm(pos[b] - pos[w])) for b in pending}
        block = max(pending, key=lambda b: np.linalg.norm(pos[b] - pos[nearest[b]]))
        bowl = nearest[block]
        pick = np.array([pos[block][0], pos[block][1], pos[block][2] + BLOCK_SIZE_M / 2])
        # Tool-tip heights: the block's top now, and where its top will be on the bowl floor.
        place = np.array([pos[bowl][0], pos[bowl][1], BOWL_FLOOR_M + BLOCK_SIZE_M])
        return np.concatenate([pick, place]).astype(np.float32)
