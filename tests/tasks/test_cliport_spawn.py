"""Analytic spawn sampling: the original's eroded free-space rule, without rendering."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tasks.cliport import spawn
from tasks.cliport.episode import sample_episode
from tasks.cliport.objects import BLOCK_SIZE_M, BOWL_RADIUS_M
from tasks.language_table.spawn import polygons_overlap

PIX = spawn.PIX_SIZE_M


def _square(xy, yaw, size=BLOCK_SIZE_M):
    h = size / 2
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
    return corners @ np.array([[c, s], [-s, c]]) + np.asarray(xy)


def _box_distance(point, xy, yaw, size=BLOCK_SIZE_M):
    """Euclidean distance from ``point`` to a rotated square (0 inside)."""
    d = np.asarray(point, float) - np.asarray(xy, float)
    c, s = math.cos(yaw), math.sin(yaw)
    u = abs(c * d[0] + s * d[1]) - size / 2
    v = abs(-s * d[0] + c * d[1]) - size / 2
    return math.hypot(max(u, 0.0), max(v, 0.0))


def _distance_to(obj, point):
    kind, xy, yaw = obj
    if kind == "block":
        return _box_distance(point, xy, yaw)
    return max(0.0, math.dist(point, xy) - BOWL_RADIUS_M)


def test_grid_and_erosion_sizes_are_the_original_ones():
    assert spawn.GRID_SHAPE == (320, 160)
    assert spawn.erode_size_px(spawn.BLOCK_SAMPLE_SIZE_M) == 18
    assert spawn.erode_size_px(spawn.BOWL_SAMPLE_SIZE_M) == 54
    assert spawn.pixel_to_xy(0, 0) == (0.25, -0.5)
    assert spawn.pixel_to_xy(319, 159) == pytest.approx((0.25 + 159 * PIX, -0.5 + 319 * PIX))
    with pytest.raises(ValueError):
        spawn.erode_size_px((0.0, 0.04))


def test_empty_workspace_keeps_the_edge_clearance():
    occ = spawn.Occupancy()
    for size, k in ((spawn.BLOCK_SAMPLE_SIZE_M, 18), (spawn.BOWL_SAMPLE_SIZE_M, 54)):
        free = spawn.free_mask(occ, size)
        rows, cols = np.nonzero(free)
        # Border zeroed, then the k x k window (rows r - k/2 .. r + k/2 - 1) must fit inside
        # it: k/2 + 1 cells from either edge, symmetric about the workspace centre.
        assert rows.min() == k // 2 + 1 and rows.max() == 320 - 1 - k // 2
        assert cols.min() == k // 2 + 1 and cols.max() == 160 - 1 - k // 2
        assert free.sum() == (rows.max() - rows.min() + 1) * (cols.max() - cols.min() + 1)


def test_sampling_draw_order_and_ranges():
    occ = spawn.Occupancy()
    rng = np.random.default_rng(7)
    xy, yaw = spawn.sample_pose(occ, spawn.BOWL_SAMPLE_SIZE_M, rng)
    ref = np.random.default_rng(7)
    free = np.flatnonzero(spawn.free_mask(occ, spawn.BOWL_SAMPLE_SIZE_M))
    row, col = divmod(int(free[ref.integers(free.size)]), 160)
    assert xy == spawn.pixel_to_xy(row, col)
    assert yaw == ref.uniform(0.0, 2 * math.pi)
    yaws = [spawn.sample_pose(occ, spawn.BLOCK_SAMPLE_SIZE_M, rng)[1] for _ in range(500)]
    assert 0.0 <= min(yaws) < 0.2 and 2 * math.pi - 0.2 < max(yaws) < 2 * math.pi


def test_returns_none_when_nothing_is_free():
    occ = spawn.Occupancy()
    occ.add_disc((0.5, 0.0), 2.0)
    rng = np.random.default_rng(0)
    assert spawn.sample_pose(occ, spawn.BLOCK_SAMPLE_SIZE_M, rng) is None
    # A hole big enough for a block but not for a bowl.
    occ = spawn.Occupancy()
    occ.grid[:] = True
    occ.grid[100:130, 50:80] = False
    assert spawn.sample_pose(occ, spawn.BOWL_SAMPLE_SIZE_M, rng) is None
    for _ in range(50):
        (x, y), _ = spawn.sample_pose(occ, spawn.BLOCK_SAMPLE_SIZE_M, rng)
        col, row = round((x - 0.25) / PIX), round((y + 0.5) / PIX)
        assert 100 + 9 <= row <= 130 - 9 and 50 + 9 <= col <= 80 - 9


def test_footprints_mark_the_cells_they_touch():
    occ = spawn.Occupancy(margin_m=0.0)
    occ.add_box((0.5, 0.0), 0.3, (BLOCK_SIZE_M, BLOCK_SIZE_M))
    occ.add_disc((0.4, 0.2), BOWL_RADIUS_M)
    cx = 0.25 + (np.arange(160) + 0.5) * PIX
    cy = -0.5 + (np.arange(320) + 0.5) * PIX
    for r in range(0, 320, 3):
        for c in range(0, 160, 3):
            p = (cx[c], cy[r])
            inside = (_box_distance(p, (0.5, 0.0), 0.3) == 0.0
                      or math.dist(p, (0.4, 0.2)) <= BOWL_RADIUS_M)
            if inside:
                assert occ.grid[r, c]
            if occ.grid[r, c]:  # never marks a cell the footprint does not come near
                assert min(_box_distance(p, (0.5, 0.0), 0.3),
                           math.dist(p, (0.4, 0.2)) - BOWL_RADIUS_M) < PIX


def test_episode_layouts_never_overlap_and_keep_the_clearance():
    half = {"block": 18 / 2 * PIX, "bowl": 54 / 2 * PIX}  # 2.8 cm and 8.4 cm
    for seed in range(300):
        layout = sample_episode(seed, "seen", "train")
        placed = []
        for kind, _, _, xy, yaw, _ in layout.objects():
            edge = min(xy[0] - 0.25, 0.75 - xy[0], xy[1] + 0.5, 0.5 - xy[1])
            assert edge >= half[kind] + PIX - 1e-9
            for other in placed:  # the free window around the centre holds no footprint
                assert _distance_to(other, xy) >= half[kind] + 0.0005 - 1e-9
            placed.append((kind, xy, yaw))
        for i, (ka, xa, ya) in enumerate(placed):
            for kb, xb, yb in placed[:i]:
                if ka == kb == "block":
                    assert not polygons_overlap(_square(xa, ya), _square(xb, yb))
                elif ka == kb == "bowl":
                    assert math.dist(xa, xb) > 2 * BOWL_RADIUS_M
                else:
                    (bxy, byaw), dxy = ((xa, ya), xb) if ka == "block" else ((xb, yb), xa)
                    assert _box_distance(dxy, bxy, byaw) > BOWL_RADIUS_M
