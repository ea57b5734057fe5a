"""Planar path planning among blocks: tangent detours for blocks, a grid wavefront for the pusher.

Obstacles are circles (centre, radius). ``next_waypoint`` gives a block's next waypoint around
the other blocks; ``GridPlanner`` finds the pusher's way through cluttered boards (gaps
between neighbouring blocks, dead ends) with a breadth-first wavefront on a 1 cm grid.
"""

from __future__ import annotations

from collections import deque

import numpy as np

Circle = tuple[np.ndarray, float]


def unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else np.array([1.0, 0.0])


def rotate2(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[float, float]:
    """Distance from ``c`` to segment ``ab`` and the segment parameter of the closest point."""
    ab = b - a
    t = float(np.clip(np.dot(c - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + t * ab - c)), t


def next_waypoint(a: np.ndarray, b: np.ndarray, obstacles: list[Circle]) -> np.ndarray:
    """Straight to ``b`` if clear, else the tangent point of the first circle in the way, on
    the side where ``b`` lies. Circles holding ``a`` or ``b`` are ignored."""
    blocking = []
    for c, r in obstacles:
        if np.linalg.norm(b - c) < r or np.linalg.norm(a - c) < r:
            continue
        dist, t = segment_distance(a, b, c)
        if dist < r:
            blocking.append((t, c, r))
    if not blocking:
        return b
    _, c, r = min(blocking, key=lambda x: x[0])
    r = r + 0.004
    to_c = c - a
    dist = float(np.linalg.norm(to_c))
    u = to_c / dist
    rel_b = b - a
    side = np.sign(u[0] * rel_b[1] - u[1] * rel_b[0]) or 1.0
    alpha = np.arcsin(min(1.0, r / dist))
    length = np.sqrt(max(dist * dist - r * r, 0.0))
    return a + rotate2(u, side * alpha) * max(length, 0.02)


def _clear(a: np.ndarray, b: np.ndarray, obstacles: list[Circle]) -> bool:
    """Segment ``ab`` stays out of every circle that holds neither end."""
    return all(segment_distance(a, b, c)[0] >= r for c, r in obstacles
               if np.linalg.norm(b - c) >= r and np.linalg.norm(a - c) >= r)


_NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


class GridPlanner:
    """Breadth-first wavefront from the goal over a grid of the effector workspace."""

    def __init__(self, x_range: tuple[float, float], y_range: tuple[float, float],
                 cell_m: float = 0.01, lookahead_cells: int = 4) -> None:
        self.x0, self.y0, self.cell = x_range[0], y_range[0], cell_m
        self.nx = int(np.ceil((x_range[1] - x_range[0]) / cell_m)) + 1
        self.ny = int(np.ceil((y_range[1] - y_range[0]) / cell_m)) + 1
        xs = self.x0 + np.arange(self.nx) * cell_m
        ys = self.y0 + np.arange(self.ny) * cell_m
        self.centres = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)
        self.lookahead = lookahead_cells

    def _cell(self, xy: np.ndarray) -> tuple[int, int]:
        i = int(np.clip(round((xy[0] - self.x0) / self.cell), 0, self.nx - 1))
        j = int(np.clip(round((xy[1] - self.y0) / self.cell), 0, self.ny - 1))
        return i, j

    def blocked(self, obstacles: list[Circle]) -> np.ndarray:
        occ = np.zeros((self.nx, self.ny), dtype=bool)
        for c, r in obstacles:
            occ |= np.sum((self.centres - c) ** 2, axis=-1) < r * r
        return occ

    def next_point(self, start: np.ndarray, goal: np.ndarray, obstacles: list[Circle]) -> np.ndarray:
        """A point a few cells along the shortest free path; ``goal`` if it is in sight."""
        if _clear(start, goal, obstacles):
            return goal
        occ = self.blocked(obstacles)
        gi, gj = self._cell(goal)
        occ[gi, gj] = False
        dist = np.full((self.nx, self.ny), -1, dtype=np.int32)
        dist[gi, gj] = 0
        queue = deque([(gi, gj)])
        si, sj = self._cell(start)
        while queue:
            i, j = queue.popleft()
            if (i, j) == (si, sj):
                break
            d = dist[i, j] + 1
            for di, dj in _NEIGHBOURS:
                a, b = i + di, j + dj
                if 0 <= a < self.nx and 0 <= b < self.ny and dist[a, b] < 0:
                    if occ[a, b] and (a, b) != (si, sj):
                        continue
                    dist[a, b] = d
                    queue.append((a, b))
        if dist[si, sj] < 0:
            # The start is walled in (inside an obstacle): step to the nearest reached cell.
            reached = np.argwhere(dist >= 0)
            if len(reached) == 0:
                return goal
            k = np.argmin(np.sum((self.centres[reached[:, 0], reached[:, 1]] - start) ** 2, axis=1))
            return self.centres[tuple(reached[k])]
        path = []
        i, j = si, sj
        for _ in range(self.lookahead):
            if dist[i, j] == 0:
                path.append(goal)
                break
            best = None
            for di, dj in _NEIGHBOURS:
                a, b = i + di, j + dj
                if 0 <= a < self.nx and 0 <= b < self.ny and 0 <= dist[a, b] < dist[i, j]:
                    if best is None or dist[a, b] < dist[best]:
                        best = (a, b)
            if best is None:
                break
            i, j = best
            path.append(self.centres[i, j])
        if not path:
            return goal
        # The farthest of those path points in straight sight (no corner cutting).
        for point in reversed(path[1:]):
            if _clear(start, point, obstacles):
                return point
        return path[0]
