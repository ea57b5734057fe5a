"""The LanguageTable board and workspace, in world metres (robot base at the origin, +x away).

In the rewards and instructions "up"/"top" is -x (toward the robot, the image top) and
"left" is -y (the image left). Values from ``language_table/environments/constants.py``.
"""

from __future__ import annotations

import numpy as np

# Visual board: 18 x 24 in, dark grey, centred at (0.35, 0); it has no collision in the original.
BOARD_SIZE_M = (0.4572, 0.6096)
BOARD_CENTER_XY = (0.35, 0.0)
BOARD_RGBA = (0.2, 0.2, 0.2, 1.0)

# Effector-target workspace (the target is clipped to it).
X_MIN, X_MAX = 0.15, 0.6
Y_MIN, Y_MAX = -0.3048, 0.3048
CENTER_X, CENTER_Y = 0.375, 0.0
WORKSPACE_BOUNDS_BUFFER = 0.08

# Spawn and task-target region: the workspace shrunk by the buffer.
SPAWN_X = (X_MIN + WORKSPACE_BOUNDS_BUFFER, X_MAX - WORKSPACE_BOUNDS_BUFFER)  # (0.23, 0.52)
SPAWN_Y = (Y_MIN + WORKSPACE_BOUNDS_BUFFER, Y_MAX - WORKSPACE_BOUNDS_BUFFER)  # (-0.2248, 0.2248)

EFFECTOR_HEIGHT_M = 0.145
BLOCK_DISTANCE_THRESHOLD = 0.0175
ARM_DISTANCE_THRESHOLD = 0.06


def target_inside_bounds(xy: np.ndarray) -> bool:
    """The original's strict check that a task target lies inside the spawn region."""
    x, y = float(xy[0]), float(xy[1])
    return SPAWN_X[0] < x < SPAWN_X[1] and SPAWN_Y[0] < y < SPAWN_Y[1]


def clip_to_workspace(xy: np.ndarray) -> np.ndarray:
    return np.array([np.clip(xy[0], X_MIN, X_MAX), np.clip(xy[1], Y_MIN, Y_MAX)])
