"""One episode as it goes to disk: camera frames, per-frame state/action, and the extras.

Rows follow LeRobot: row ``t`` holds the observation at frame ``t`` and the action being
executed from it. LanguageTable records one row per control step plus the final frame (whose
action is zero and ``done`` is True); CLIPort records the frames of each pick-and-place, every
row carrying that step's action and ``primitive_index``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class EpisodeRecord:
    seed: int
    instruction: str                 # LeRobot's "task" string
    frames: np.ndarray               # (T, H, W, 3) uint8, the camera
    state: np.ndarray                # (T, S) float32: observation.state (effector position)
    action: np.ndarray               # (T, A) float32
    masks: np.ndarray                # (T, H, W) uint8 labels: 0 background, i+1 = objects[i], 255 robot
    objects: list[str]               # object names, in label order
    object_states: np.ndarray        # (T, n_objects, 4) float32: x, y, z, yaw per object
    object_info: dict[str, dict[str, str]]  # per object: static facts (colour, shape, kind, role)
    done: np.ndarray                 # (T,) bool: True on the last row
    primitive_index: np.ndarray      # (T,) int64: the control step each row belongs to
    success: bool
    meta: dict[str, Any] = field(default_factory=dict)  # task name, steps, attempt, variant, ...

    def __post_init__(self) -> None:
        t = len(self.frames)
        for name in ("state", "action", "masks", "object_states", "done", "primitive_index"):
            if len(getattr(self, name)) != t:
                raise ValueError(f"{name} has {len(getattr(self, name))} rows, frames have {t}")
        if self.frames.dtype != np.uint8 or self.frames.ndim != 4 or self.frames.shape[-1] != 3:
            raise ValueError(f"frames must be (T, H, W, 3) uint8, got {self.frames.shape} "
                             f"{self.frames.dtype}")
        if self.masks.shape[:3] != self.frames.shape[:3]:
            raise ValueError(f"masks {self.masks.shape} do not match frames {self.frames.shape}")
        if self.object_states.shape[1:] != (len(self.objects), 4):
            raise ValueError(f"object_states must be (T, {len(self.objects)}, 4), got "
                             f"{self.object_states.shape}")

    @property
    def length(self) -> int:
        return len(self.frames)
