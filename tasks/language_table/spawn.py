"""Overlap-free block layouts: the footprint-aware replacement for the original's spawn rule.

The original accepts a block if its centre is > 0.0175 m from the others (smaller than a
block), so blocks may spawn overlapping and 200 settle steps push them apart. We instead test
the blocks' convex footprints (separating-axis test, with a small clearance), so a layout never
overlaps and needs no settling, while blocks may still start as close as in the original.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _rotate(poly: np.ndarray, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return poly @ np.array([[c, s], [-s, c]])


def _axes(poly: np.ndarray) -> np.ndarray:
    edges = np.roll(poly, -1, axis=0) - poly
    normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def polygons_overlap(a: np.ndarray, b: np.ndarray, clearance: float = 0.0) -> bool:
    """Whether convex polygons ``a`` and ``b`` (N, 2) come closer than ``clearance`` on every axis."""
    for axis in np.concatenate([_axes(a), _axes(b)]):
        pa, pb = a @ axis, b @ axis
        if pa.max() + clearance <= pb.min() or pb.max() + clearance <= pa.min():
            return False
    return True


@dataclass(frozen=True)
class SpawnRule:
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    clearance_m: float = 0.002          # gap kept between footprints
    min_effector_distance_m: float = 0.06  # the original's ARM_DISTANCE_THRESHOLD
    max_attempts: int = 20              # per block, as the original


def sample_layout(footprints: dict[str, np.ndarray], effector_xy: np.ndarray, rule: SpawnRule,
                  rng: np.random.Generator) -> dict[str, tuple[np.ndarray, float]] | None:
    """Place each block in order (xy uniform, yaw uniform in [0, 2pi)); None if one cannot fit."""
    placed: dict[str, tuple[np.ndarray, float]] = {}
    outlines: list[np.ndarray] = []
    for name, poly in footprints.items():
        for _ in range(rule.max_attempts):
            xy = np.array([rng.uniform(*rule.x_range), rng.uniform(*rule.y_range)])
            yaw = float(rng.uniform(0.0, 2 * np.pi))
            if np.linalg.norm(xy - effector_xy) <= rule.min_effector_distance_m:
                continue
            outline = _rotate(poly, yaw) + xy
            if any(polygons_overlap(outline, o, rule.clearance_m) for o in outlines):
                continue
            placed[name] = (xy, yaw)
            outlines.append(outline)
            break
        else:
            return None
    return placed
