"""Per-episode sampling of put-block-in-bowl (``PutBlockInBowlUnseenColors.reset``, §1.5).

Order of draws, as the original:

1. ``n_bowls = rng.integers(1, 4)``, then ``n_blocks = rng.integers(1, n_bowls + 1)``
   (P(1, 2, 3 blocks) = 11/18, 5/18, 2/18).
2. The (block, bowl) colour pair: ``random.Random(seed).sample(pool, 2)``. For ``seen`` and
   ``unseen`` this is the very pair the original draws after ``random.seed(seed)`` in
   ``demos.py``; for ``full`` our pool order is fixed (see ``colors``).
3. The target bowls' poses, then the target blocks' (``spawn.sample_pose`` each).
4. Six distractors: a block if ``rng.random() > 0.5`` else a bowl, then its pose; distractor
   k gets ``distractor_colors(block, bowl)[k]``.

Numpy draws come from ``np.random.default_rng(seed)``: the original's legacy
``np.random.RandomState`` stream cannot be matched anyway, since its poses come from rendered
masks (quirk 10), so layouts never equal the original's. When a pose cannot be placed (the
original then loops forever or fails, quirk 9) the whole numpy part is redrawn from
``np.random.default_rng((seed, attempt))``, attempt = 1, 2, ...; the colour pair stays the
seed's. ``EpisodeLayout.attempt`` records which draw was used.

Heights are implied: a block's centre is at z = ``BLOCK_SIZE_M / 2``, a bowl's origin at 0.
"""

from __future__ import annotations

import random
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from tasks.cliport import spawn
from tasks.cliport.colors import N_DISTRACTORS, color_pool, distractor_colors, rgba
from tasks.cliport.instructions import instruction as make_instruction
from tasks.cliport.objects import BLOCK_SIZE_M, BOWL_RADIUS_M, add_block, add_bowl

__all__ = [
    "MAX_ATTEMPTS",
    "Distractor",
    "EpisodeLayout",
    "Placement",
    "add_layout",
    "sample_episode",
]

MAX_ATTEMPTS = 100  # layout redraws before giving up (never reached in practice)


class Placement(NamedTuple):
    name: str
    xy: tuple[float, float]
    yaw: float


class Distractor(NamedTuple):
    kind: str  # "block" or "bowl"
    name: str
    color: str
    xy: tuple[float, float]
    yaw: float


@dataclass(frozen=True)
class EpisodeLayout:
    """Everything an episode's reset needs: counts, colours, poses, instruction, step limit."""

    seed: int
    variant: str
    split: str
    n_bowls: int
    n_blocks: int
    block_color: str
    bowl_color: str
    target_bowls: tuple[Placement, ...]  # fixed to the world
    target_blocks: tuple[Placement, ...]
    distractors: tuple[Distractor, ...]  # distractor bowls are movable
    instruction: str
    max_steps: int  # n_blocks + 1: "only one mistake allowed"
    attempt: int = 0  # 0: drawn from default_rng(seed); a > 0: from default_rng((seed, a))

    def objects(self) -> list[tuple[str, str, str, tuple[float, float], float, bool]]:
        """(kind, name, colour, xy, yaw, fixed) of every object, in spawn order."""
        out = [("bowl", p.name, self.bowl_color, p.xy, p.yaw, True) for p in self.target_bowls]
        out += [("block", p.name, self.block_color, p.xy, p.yaw, False)
                for p in self.target_blocks]
        out += [(d.kind, d.name, d.color, d.xy, d.yaw, False) for d in self.distractors]
        return out


class _NoRoom(Exception):
    pass


def _place(occ: spawn.Occupancy, kind: str, rng: np.random.Generator
           ) -> tuple[tuple[float, float], float]:
    size = spawn.BLOCK_SAMPLE_SIZE_M if kind == "block" else spawn.BOWL_SAMPLE_SIZE_M
    pose = spawn.sample_pose(occ, size, rng)
    if pose is None:
        raise _NoRoom
    xy, yaw = pose
    if kind == "block":
        occ.add_box(xy, yaw, (BLOCK_SIZE_M, BLOCK_SIZE_M))
    else:
        occ.add_disc(xy, BOWL_RADIUS_M)
    return xy, yaw


def _draw(rng: np.random.Generator, block_color: str, bowl_color: str):
    n_bowls = int(rng.integers(1, 4))
    n_blocks = int(rng.integers(1, n_bowls + 1))
    occ = spawn.Occupancy()
    bowls = tuple(Placement(f"bowl_target_{i}", *_place(occ, "bowl", rng))
                  for i in range(n_bowls))
    blocks = tuple(Placement(f"block_target_{i}", *_place(occ, "block", rng))
                   for i in range(n_blocks))
    colors = distractor_colors(block_color, bowl_color)
    distractors = []
    for k in range(N_DISTRACTORS):
        kind = "block" if rng.random() > 0.5 else "bowl"
        distractors.append(Distractor(kind, f"{kind}_distractor_{k}", colors[k],
                                      *_place(occ, kind, rng)))
    return n_bowls, n_blocks, bowls, blocks, tuple(distractors)


def sample_episode(seed: int, variant: str, split: str) -> EpisodeLayout:
    """The layout of episode ``seed`` of ``put-block-in-bowl-{variant}`` in ``split``.

    Deterministic in (seed, variant, split), and independent of ``PYTHONHASHSEED``. Raises
    ValueError for an unknown variant or split.
    """
    pool = color_pool(variant, split)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    seed = int(seed)
    block_color, bowl_color = random.Random(seed).sample(pool, 2)
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng(seed if attempt == 0 else (seed, attempt))
        try:
            n_bowls, n_blocks, bowls, blocks, distractors = _draw(rng, block_color, bowl_color)
        except _NoRoom:
            continue
        return EpisodeLayout(
            seed=seed, variant=variant, split=split, n_bowls=n_bowls, n_blocks=n_blocks,
            block_color=block_color, bowl_color=bowl_color, target_bowls=bowls,
            target_blocks=blocks, distractors=distractors,
            instruction=make_instruction(block_color, bowl_color), max_steps=n_blocks + 1,
            attempt=attempt)
    raise RuntimeError(f"seed {seed}: no layout fits after {MAX_ATTEMPTS} draws")


def add_layout(spec: mujoco.MjSpec, layout: EpisodeLayout) -> None:
    """Add every object of ``layout`` to ``spec`` at its spawn pose (target bowls fixed)."""
    for kind, name, color, (x, y), yaw, fixed in layout.objects():
        if kind == "block":
            add_block(spec, name, rgba(color), pos=(x, y, BLOCK_SIZE_M / 2), yaw=yaw)
        else:
            add_bowl(spec, name, rgba(color), fixed=fixed, pos=(x, y, 0.0), yaw=yaw)
