"""Objects that stay in a compiled model but can be taken out of play between episodes.

Scenes whose object set changes per episode (N_CHOOSE_K subsets, CLIPort's distractors) are
compiled once with every object; an object out of play has its collisions and gravity turned
off (so it floats, touching nothing, wherever the task parks it) and back on when it returns.
"""

from __future__ import annotations

from typing import Iterable

import mujoco
import numpy as np


class Parking:
    def __init__(self, model: mujoco.MjModel, bodies: Iterable[str]) -> None:
        self.body = {n: model.body(n).id for n in bodies}
        self.geoms = {n: np.flatnonzero(model.geom_bodyid == b) for n, b in self.body.items()}
        self._contype = {n: model.geom_contype[g].copy() for n, g in self.geoms.items()}
        self._conaffinity = {n: model.geom_conaffinity[g].copy() for n, g in self.geoms.items()}
        self._gravcomp = {n: float(model.body_gravcomp[b]) for n, b in self.body.items()}

    def set_in_play(self, model: mujoco.MjModel, name: str, in_play: bool) -> None:
        g = self.geoms[name]
        model.geom_contype[g] = self._contype[name] if in_play else 0
        model.geom_conaffinity[g] = self._conaffinity[name] if in_play else 0
        model.body_gravcomp[self.body[name]] = self._gravcomp[name] if in_play else 1.0
