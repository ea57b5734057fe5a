"""Procedural meshes for the four LanguageTable block shapes (our geometry, not the original OBJs).

Each shape is a 2-D outline in the block frame (x, y in metres, counter-clockwise) extruded from
z = 0 to z = ``BLOCK_HEIGHT_M``. The footprints (x extent x y extent at yaw 0) match the bounding
boxes of the original meshes, as listed in the LanguageTable reference:

* cube      0.0397 x 0.0397, top edges chamfered at 45 deg by 1.9 mm (top cap 12.89 cm^2);
* moon      0.0525 x 0.0257, a crescent whose concave side (notch) faces +y; at x = 0 the notch is
            empty for y in [+0.006, +0.01285]; the two horn tips are the bounding box's +y corners;
* pentagon  0.0444 x 0.0413, a regular pentagon (apex at +y) stretched to that box;
* star      0.0444 x 0.0408, a 5-point star (tip at +y, inner/outer radius 0.5) stretched to fit.

The block frame's origin is the centre of the footprint bounding box, at the bottom face. This is
the block's reference point (the original uses its mesh origin). It is not the area centroid:
for the moon the centroid lies 0.47 mm towards -y (``MOON_AREA_CENTROID_Y``), for the pentagon and
star about 2.2 mm towards -y. The +y apex of the pentagon and star is our choice (the original
OBJs were not available to check).

``python -m tasks.language_table.block_meshes [--out DIR]`` writes ``{moon,cube,star,pentagon}.obj``
(default: ``assets/language_table/blocks/``). Output is deterministic: fixed vertex order and
6-decimal coordinates, each file written to a temporary name and then renamed.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sandbox.atomic import write_text_atomic

BLOCK_HEIGHT_M = 0.0381
SHAPES = ("moon", "cube", "star", "pentagon")

CUBE_SIZE_M = 0.0397
CUBE_BEVEL_M = 0.0019  # (0.0397 - 2 * 0.0019)^2 = 12.89 cm^2 top cap
MOON_SIZE_M = (0.0525, 0.0257)
MOON_NOTCH_Y_M = 0.006  # the inner (concave) arc crosses x = 0 here
PENTAGON_SIZE_M = (0.0444, 0.0413)
STAR_SIZE_M = (0.0444, 0.0408)
STAR_INNER_RATIO = 0.5

_MOON_SEGMENTS = 32  # segments along each of the moon's two arcs

DEFAULT_OUT_DIR = Path(__file__).resolve().parents[2] / "assets" / "language_table" / "blocks"


@dataclass(frozen=True)
class Profile:
    """A horizontal cross-section with its cap triangulation.

    ``outline`` is a closed counter-clockwise polygon (n, 2); ``extra`` (m, 2) are interior points
    (e.g. a fan centre); ``triangles`` (k, 3) index into ``concat(outline, extra)`` and are
    counter-clockwise seen from +z. The triangulation tiles the polygon exactly, so it also works
    for non-convex outlines.
    """

    outline: np.ndarray
    extra: np.ndarray
    triangles: np.ndarray


@dataclass(frozen=True)
class TriMesh:
    vertices: np.ndarray  # (V, 3) float, metres
    faces: np.ndarray  # (F, 3) int, 0-based, counter-clockwise seen from outside


def _fit_box(points: np.ndarray, size: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Affine map (scale, shift) taking the points' bounding box onto ``size`` centred at 0."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    scale = np.asarray(size) / (hi - lo)
    shift = -(lo + hi) / 2 * scale
    return scale, shift


def _fan(n: int) -> np.ndarray:
    """Fan from the extra point (index n) over an n-gon outline."""
    return np.array([(n, i, (i + 1) % n) for i in range(n)], dtype=int)


def cube_profile(inset: float = 0.0) -> Profile:
    half = CUBE_SIZE_M / 2 - inset
    outline = np.array([(-half, -half), (half, -half), (half, half), (-half, half)])
    return Profile(outline, np.zeros((0, 2)), np.array([(0, 1, 2), (0, 2, 3)]))


def pentagon_profile() -> Profile:
    ang = np.pi / 2 + 2 * np.pi * np.arange(5) / 5
    pts = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    scale, shift = _fit_box(pts, PENTAGON_SIZE_M)
    centre = shift[None, :]  # image of the circumcentre
    return Profile(pts * scale + shift, centre, _fan(5))


def star_profile() -> Profile:
    ang = np.pi / 2 + np.pi * np.arange(10) / 5  # tips at even indices, inner corners at odd
    radius = np.where(np.arange(10) % 2 == 0, 1.0, STAR_INNER_RATIO)
    pts = radius[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    scale, shift = _fit_box(pts[::2], STAR_SIZE_M)  # the tips set the bounding box
    # The star is star-shaped about its centre, and an affine map keeps that, so a fan is valid.
    return Profile(pts * scale + shift, shift[None, :], _fan(10))


def _moon_circles() -> tuple[tuple[float, float], tuple[float, float]]:
    """(centre_y, radius) of the outer and inner circles, both centred on x = 0.

    The outer circle passes through the bottom (0, -h) and both tips (+-w, +h); the inner circle
    through both tips and (0, MOON_NOTCH_Y_M). w, h are the half extents.
    """
    w, h = MOON_SIZE_M[0] / 2, MOON_SIZE_M[1] / 2
    c_out = w**2 / (4 * h)  # from w^2 + (h - c)^2 = (c + h)^2
    r_out = c_out + h
    a = MOON_NOTCH_Y_M
    c_in = (w**2 + h**2 - a**2) / (2 * (h - a))  # from w^2 + (h - c)^2 = (c - a)^2
    r_in = c_in - a
    return (c_out, r_out), (c_in, r_in)


def moon_profile() -> Profile:
    """Crescent between two arcs; caps triangulated as a strip of vertical-sided trapezoids."""
    (c_out, r_out), (c_in, r_in) = _moon_circles()
    w, h = MOON_SIZE_M[0] / 2, MOON_SIZE_M[1] / 2
    # Outer arc, left tip -> bottom -> right tip. The tips lie just below the outer centre, so
    # x is monotonic along the arc and the tips are the extreme x.
    theta_tip = np.arcsin(w / r_out)
    theta = np.linspace(-theta_tip, theta_tip, _MOON_SEGMENTS + 1)
    outer = np.stack([r_out * np.sin(theta), c_out - r_out * np.cos(theta)], axis=1)
    outer[0], outer[-1] = (-w, h), (w, h)  # exact tips
    # Inner arc at the same x as the outer points, without the shared tips.
    xi = outer[1:-1, 0]
    inner = np.stack([xi, c_in - np.sqrt(r_in**2 - xi**2)], axis=1)
    n = _MOON_SEGMENTS
    outline = np.concatenate([outer, inner[::-1]])  # CCW: bottom left->right, top right->left

    def o(k: int) -> int:
        return k

    def i(k: int) -> int:  # inner point at outer index k (0 < k < n); the tips are shared
        return k if k in (0, n) else 2 * n - k

    tris = []
    for k in range(n):
        if k != n - 1:
            tris.append((o(k), o(k + 1), i(k + 1)))
        if k != 0:
            tris.append((o(k), i(k + 1), i(k)))
    return Profile(outline, np.zeros((0, 2)), np.array(tris, dtype=int))


def profile(shape: str) -> Profile:
    """The (bottom) cross-section of a shape."""
    makers = {
        "moon": moon_profile,
        "cube": cube_profile,
        "star": star_profile,
        "pentagon": pentagon_profile,
    }
    if shape not in makers:
        raise ValueError(f"unknown block shape {shape!r}; valid: {', '.join(SHAPES)}")
    return makers[shape]()


def extrude(levels: list[tuple[Profile, float]]) -> TriMesh:
    """Stack same-topology profiles at increasing z into a closed, outward-oriented solid.

    Consecutive outlines are joined by side walls; the first profile caps the bottom (faces
    flipped to point -z) and the last caps the top.
    """
    n = len(levels[0][0].outline)
    verts = [np.column_stack([p.outline, np.full(n, z)]) for p, z in levels]
    bottom, z0 = levels[0]
    top, z1 = levels[-1]
    m = len(bottom.extra)
    verts.append(np.column_stack([bottom.extra, np.full(m, z0)]))
    verts.append(np.column_stack([top.extra, np.full(m, z1)]))
    ring = [j * n for j in range(len(levels))]
    bottom_extra, top_extra = len(levels) * n, len(levels) * n + m

    def cap_index(local: np.ndarray, ring_start: int, extra_start: int) -> np.ndarray:
        return np.where(local < n, local + ring_start, local - n + extra_start)

    faces = [cap_index(bottom.triangles[:, ::-1], ring[0], bottom_extra)]
    for lo, hi in zip(ring[:-1], ring[1:]):
        a = np.arange(n)
        b = (a + 1) % n
        # Edge a->b of a CCW outline has the solid on its left, so (lo_a, lo_b, hi_b) faces out.
        faces.append(np.stack([lo + a, lo + b, hi + b], axis=1))
        faces.append(np.stack([lo + a, hi + b, hi + a], axis=1))
    faces.append(cap_index(top.triangles, ring[-1], top_extra))
    return TriMesh(np.concatenate(verts), np.concatenate(faces).astype(int))


def block_mesh(shape: str) -> TriMesh:
    """The closed mesh of one block shape, bottom at z = 0, top at ``BLOCK_HEIGHT_M``."""
    if shape == "cube":
        return extrude(
            [
                (cube_profile(), 0.0),
                (cube_profile(), BLOCK_HEIGHT_M - CUBE_BEVEL_M),
                (cube_profile(inset=CUBE_BEVEL_M), BLOCK_HEIGHT_M),
            ]
        )
    p = profile(shape)
    return extrude([(p, 0.0), (p, BLOCK_HEIGHT_M)])


def polygon_area_centroid(outline: np.ndarray) -> tuple[float, np.ndarray]:
    """Shoelace area and area centroid of a simple CCW polygon."""
    x, y = outline[:, 0], outline[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    cx = ((x + xn) * cross).sum() / (6 * area)
    cy = ((y + yn) * cross).sum() / (6 * area)
    return float(area), np.array([cx, cy])


MOON_AREA_CENTROID_Y = float(polygon_area_centroid(moon_profile().outline)[1][1])


def _fmt(value: float) -> str:
    return f"{round(float(value), 6) + 0.0:.6f}"  # + 0.0 turns -0.0 into 0.0


def to_obj(mesh: TriMesh, name: str) -> str:
    lines = [
        f"# LanguageTable {name} block: generated by tasks/language_table/block_meshes.py",
        "# metres, block frame: z up, bottom at z=0, origin at the footprint bounding-box centre",
        f"o {name}",
    ]
    lines += [f"v {_fmt(x)} {_fmt(y)} {_fmt(z)}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    return "\n".join(lines) + "\n"


def write_meshes(out_dir: Path | str = DEFAULT_OUT_DIR) -> list[Path]:
    """Write ``<shape>.obj`` for every shape into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for shape in SHAPES:
        path = out / f"{shape}.obj"
        write_text_atomic(path, to_obj(block_mesh(shape), shape), encoding="ascii")
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT_DIR, help="output directory")
    args = parser.parse_args(argv)
    for path in write_meshes(args.out):
        print(path)


if __name__ == "__main__":
    main()
