"""Analytic spawn sampling: the original's ``Task.get_random_pose`` without rendering.

The original renders the oracle camera before every object, builds a 320 x 160 heightmap of
the workspace (x in [0.25, 0.75], y in [-0.5, 0.5], 3.125 mm cells) with a segmentation mask,
marks as free every cell not showing an object, zeroes the 1-cell border, erodes the free
mask with a k x k square (k = round(sqrt(w^2 + h^2) / pix): 18 cells for a block, 54 for a
bowl) and picks a free cell uniformly; yaw is uniform in [0, 2 pi). That makes layouts
depend on the renderer (quirk 10) and costs ~0.6 s per object.

Here the occupancy grid is rasterised from the footprints of the objects placed so far
(rotated squares for blocks, discs for bowls); the robot, table and floor count as free, as
in the original (quirk 11). A cell is occupied when the footprint comes within half a cell
diagonal of its centre (so any cell the footprint touches, close to the renderer's "any
camera sample in the cell hits the object") plus ``margin_m``. The margin covers the
original's rounding: an 18-cell window is 56.25 mm, a 4 cm block's diagonal 56.57 mm, so
without it two blocks could overlap by 0.16 mm. Cell (row, col) maps to
(x, y) = (0.25 + col * pix, -0.5 + row * pix), as ``utils.pix_to_xyz``; with cv2's kernel
anchor this puts the sampled centre exactly in the middle of its free k x k window.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

__all__ = [
    "BLOCK_SAMPLE_SIZE_M",
    "BOWL_SAMPLE_SIZE_M",
    "GRID_SHAPE",
    "PIX_SIZE_M",
    "WORKSPACE_X",
    "WORKSPACE_Y",
    "Occupancy",
    "erode_size_px",
    "free_mask",
    "pixel_to_xy",
    "sample_pose",
]

PIX_SIZE_M = 0.003125
WORKSPACE_X = (0.25, 0.75)
WORKSPACE_Y = (-0.5, 0.5)
GRID_SHAPE = (320, 160)  # (rows along y, cols along x)
# The size arguments the original passes to get_random_pose (only x and y matter here).
BLOCK_SAMPLE_SIZE_M = (0.04, 0.04)
BOWL_SAMPLE_SIZE_M = (0.12, 0.12)

_ROWS = np.arange(GRID_SHAPE[0])
_COLS = np.arange(GRID_SHAPE[1])
# Cell centres (the heightmap bins points with floor(), so cell i spans [i, i + 1) * pix).
_CX = WORKSPACE_X[0] + (_COLS + 0.5) * PIX_SIZE_M  # (160,)
_CY = WORKSPACE_Y[0] + (_ROWS + 0.5) * PIX_SIZE_M  # (320,)
_HALF_DIAG = PIX_SIZE_M * math.sqrt(0.5)


def pixel_to_xy(row: int, col: int) -> tuple[float, float]:
    """Heightmap cell -> world xy, as the original's ``pix_to_xyz`` (the cell's low corner)."""
    return (WORKSPACE_X[0] + col * PIX_SIZE_M, WORKSPACE_Y[0] + row * PIX_SIZE_M)


def erode_size_px(size_xy: Sequence[float]) -> int:
    """k = round(sqrt(w^2 + h^2) / pix): 18 for a 4 cm block, 54 for the 12 cm bowl size."""
    w, h = float(size_xy[0]), float(size_xy[1])
    if w <= 0 or h <= 0:
        raise ValueError(f"object size must be positive, got {size_xy!r}")
    return int(np.round(math.hypot(w, h) / PIX_SIZE_M))


class Occupancy:
    """The workspace heightmap's object mask, built from footprints instead of a render."""

    def __init__(self, margin_m: float = 0.0005) -> None:
        if margin_m < 0:
            raise ValueError(f"margin must be >= 0, got {margin_m}")
        self.margin_m = margin_m
        self.grid = np.zeros(GRID_SHAPE, dtype=bool)  # True = an object covers the cell

    def _window(self, xy: Sequence[float], reach: float) -> tuple[slice, slice]:
        """Rows and cols whose centres lie within ``reach`` (+ the marking pad) of ``xy``."""
        pad = reach + _HALF_DIAG + self.margin_m + PIX_SIZE_M
        c0, c1 = np.searchsorted(_CX, [xy[0] - pad, xy[0] + pad])
        r0, r1 = np.searchsorted(_CY, [xy[1] - pad, xy[1] + pad])
        return slice(int(r0), int(r1)), slice(int(c0), int(c1))

    def _mark(self, rows: slice, cols: slice, sdf: np.ndarray) -> None:
        self.grid[rows, cols] |= sdf < _HALF_DIAG + self.margin_m

    def add_box(self, xy: Sequence[float], yaw: float, size_xy: Sequence[float]) -> None:
        """A rectangle ``size_xy`` (x, y extent at yaw 0) centred at ``xy``, turned by ``yaw``."""
        w, h = float(size_xy[0]) / 2, float(size_xy[1]) / 2
        rows, cols = self._window(xy, math.hypot(w, h))
        dx = _CX[None, cols] - float(xy[0])
        dy = _CY[rows, None] - float(xy[1])
        c, s = math.cos(yaw), math.sin(yaw)
        u = np.abs(c * dx + s * dy) - w  # box frame, minus the half extents
        v = np.abs(-s * dx + c * dy) - h
        outside = np.hypot(np.maximum(u, 0), np.maximum(v, 0))
        self._mark(rows, cols, outside + np.minimum(np.maximum(u, v), 0))

    def add_disc(self, xy: Sequence[float], radius: float) -> None:
        """A disc of ``radius`` centred at ``xy``."""
        rows, cols = self._window(xy, radius)
        dist = np.hypot(_CX[None, cols] - float(xy[0]), _CY[rows, None] - float(xy[1]))
        self._mark(rows, cols, dist - radius)


def free_mask(occupancy: Occupancy, size_xy: Sequence[float]) -> np.ndarray:
    """(320, 160) uint8, 1 where an object of ``size_xy`` may be centred (the eroded mask)."""
    free = (~occupancy.grid).astype(np.uint8)
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = 0
    k = erode_size_px(size_xy)
    return cv2.erode(free, np.ones((k, k), np.uint8))


def sample_pose(occupancy: Occupancy, size_xy: Sequence[float],
                rng: np.random.Generator) -> tuple[tuple[float, float], float] | None:
    """A uniformly random free centre and a yaw uniform in [0, 2 pi); None if nothing is free.

    Draws one integer (the cell) then one float (the yaw) from ``rng``, the original's order.
    The occupancy is not updated; add the placed object to it yourself.
    """
    free = np.flatnonzero(free_mask(occupancy, size_xy).view(bool))  # bool: 3x faster
    if free.size == 0:
        return None
    row, col = divmod(int(free[rng.integers(free.size)]), GRID_SHAPE[1])
    yaw = float(rng.uniform(0.0, 2.0 * math.pi))
    return pixel_to_xy(row, col), yaw
