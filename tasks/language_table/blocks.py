"""The LanguageTable block catalogue: 4 colours x 4 shapes, the block sets and the N_CHOOSE_K split.

Names and orders follow ``language_table/environments/blocks.py`` of the original. The bodies
live in ``assets/language_table/blocks.xml``; ``add_blocks`` attaches some of them to a scene as
body / free joint / geom ``"block_<name>"``. A block's position is its frame origin: the centre of
its footprint bounding box at the bottom face (see ``block_meshes``).
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Iterable

import mujoco
import numpy as np

from sandbox.assets import asset_path
from tasks.language_table import block_meshes
from tasks.language_table.block_meshes import BLOCK_HEIGHT_M, SHAPES

__all__ = [
    "ALL_BLOCKS",
    "BLOCK_HEIGHT_M",
    "BLOCK_MASS_KG",
    "BLOCK_PREFIX",
    "BLOCK_SETS",
    "COLORS",
    "FOOTPRINT_M",
    "MAX_K",
    "MIN_K",
    "SHAPES",
    "SPLITS",
    "add_blocks",
    "block_color",
    "block_shape",
    "footprint_polygon",
    "nchoosek_combinations",
]

COLORS: dict[str, tuple[float, float, float, float]] = {
    "red": (1.0, 0.4, 0.4, 1.0),
    "blue": (0.4, 0.4, 1.0, 1.0),
    "green": (0.4, 1.0, 0.4, 1.0),
    "yellow": (1.0, 1.0, 0.4, 1.0),
}
# Colour-major, as ``itertools.product(COLORS, SHAPES)`` in the original.
ALL_BLOCKS: tuple[str, ...] = tuple(f"{c}_{s}" for c, s in itertools.product(COLORS, SHAPES))

# World x extent, world y extent at yaw 0 (the original OBJ bounding boxes).
FOOTPRINT_M: dict[str, tuple[float, float]] = {
    "moon": block_meshes.MOON_SIZE_M,
    "cube": (block_meshes.CUBE_SIZE_M, block_meshes.CUBE_SIZE_M),
    "star": block_meshes.STAR_SIZE_M,
    "pentagon": block_meshes.PENTAGON_SIZE_M,
}
BLOCK_MASS_KG = 0.01
BLOCK_PREFIX = "block_"  # compiled names are "block_<color>_<shape>"

BLOCK_SETS: dict[str, tuple[str, ...]] = {
    "block4": ("red_moon", "blue_cube", "green_star", "yellow_pentagon"),
    "block8": (
        "red_moon",
        "red_pentagon",
        "blue_moon",
        "blue_cube",
        "green_cube",
        "green_star",
        "yellow_star",
        "yellow_pentagon",
    ),
    "nchoosek": ALL_BLOCKS,
}

MIN_K, MAX_K = 4, 10
SPLITS = ("train", "test")
_TRAIN_FRACTION = 0.9


def _check_block(name: str) -> None:
    if name not in ALL_BLOCKS:
        raise ValueError(f"unknown block {name!r}; valid: {', '.join(ALL_BLOCKS)}")


def block_color(name: str) -> str:
    """``"red_moon"`` -> ``"red"``."""
    _check_block(name)
    return name.split("_", 1)[0]


def block_shape(name: str) -> str:
    """``"red_moon"`` -> ``"moon"``."""
    _check_block(name)
    return name.split("_", 1)[1]


@functools.cache
def _split_combinations() -> dict[str, tuple[tuple[str, ...], ...]]:
    combos: list[tuple[str, ...]] = []
    for k in range(MIN_K, MAX_K + 1):
        combos.extend(itertools.combinations(ALL_BLOCKS, k))
    np.random.RandomState(seed=0).shuffle(combos)  # the original's seeded in-place shuffle
    cut = int(len(combos) * _TRAIN_FRACTION)
    return {"train": tuple(combos[:cut]), "test": tuple(combos[cut:])}


def nchoosek_combinations(split: str) -> list[tuple[str, ...]]:
    """The original's N_CHOOSE_K block subsets: 52,158 ``"train"`` or 5,796 ``"test"``.

    All k-subsets of ``ALL_BLOCKS`` for k = 4..10 (itertools order, increasing k), shuffled with
    ``np.random.RandomState(seed=0)``; the first 90 % are train. Computed once, then cached.
    """
    if split not in SPLITS:
        raise ValueError(f"unknown N_CHOOSE_K split {split!r}; valid: {', '.join(SPLITS)}")
    return list(_split_combinations()[split])


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain), collinear points dropped."""
    pts = sorted(set(map(tuple, np.round(points, 12))))

    def half(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2:
                (ax, ay), (bx, by) = out[-2], out[-1]
                if (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax) > 1e-15:
                    break
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


@functools.cache
def _footprint_polygon(shape: str) -> np.ndarray:
    hull = _convex_hull(block_meshes.profile(shape).outline)
    hull.setflags(write=False)
    return hull


def footprint_polygon(name_or_shape: str) -> np.ndarray:
    """Convex-hull outline (N, 2), counter-clockwise, in the block frame (yaw 0), in metres.

    This is the shape that collides (MuJoCo uses the mesh's convex hull). Accepts a shape
    (``"moon"``) or a block name (``"red_moon"``). The array is read-only.
    """
    shape = name_or_shape if name_or_shape in SHAPES else block_shape(name_or_shape)
    return _footprint_polygon(shape)


def add_blocks(spec: mujoco.MjSpec, names: Iterable[str]) -> None:
    """Attach the named blocks from ``blocks.xml`` to ``spec.worldbody``.

    In the compiled model each block is body, free joint and geom ``"block_<name>"``; the meshes
    and materials come along as ``"block_<shape>"`` and ``"block_<color>"`` (all four of each,
    whichever blocks are named). Call it once per spec. Unknown or repeated names raise ValueError.
    """
    names = list(names)
    for name in names:
        _check_block(name)
    if len(set(names)) != len(names):
        raise ValueError(f"repeated block names in {names}")
    if spec.mesh(f"{BLOCK_PREFIX}{SHAPES[0]}") is not None:
        raise ValueError("this spec already has the blocks' meshes; call add_blocks once per spec")
    child = mujoco.MjSpec.from_file(str(asset_path("language_table", "blocks.xml")))
    for mesh in child.meshes:  # absolute paths: the parent spec may live in another directory
        mesh.file = str(asset_path("language_table", mesh.file))
    for name in names:
        spec.worldbody.add_frame().attach_body(child.body(name), BLOCK_PREFIX, "")
