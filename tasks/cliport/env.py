"""``PutBlockInBowl-v0``: the Gymnasium entry point for every colour variant and split."""

from __future__ import annotations

from collections.abc import Mapping

from sandbox.env import TabletopEnv
from sandbox.render import DEFAULT_FRAMING
from tasks.cliport.task import MAX_BLOCKS, PutBlockInBowlTask

IMAGE_SIZE = (336, 336)  # the paper's CLIPort frames


def make_env(variant: str = "seen", split: str = "test", render_mode: str | None = None,
             image_size: tuple[int, int] | None = IMAGE_SIZE,
             render_size: tuple[int, int] | None = None, camera: str | None = None,
             max_episode_steps: int = MAX_BLOCKS + 1, place_yaw: bool = False,
             framing: str = DEFAULT_FRAMING,
             perturb: Mapping[str, int] | None = None) -> TabletopEnv:
    """Each episode also stops after its own n_blocks + 1 steps (the original's limit).
    ``framing`` is accepted for a uniform interface; the square CLIPort camera has no other
    aspect of its own, so it changes nothing.

    ``place_yaw=True`` makes the action 7-D: pick xyz, place xyz, place yaw (radians).
    ``perturb``: {factor: level} of ``sandbox.perturb.FACTORS``, e.g. {"lighting": 2}.
    """
    return TabletopEnv(
        PutBlockInBowlTask(variant=variant, split=split, place_yaw=place_yaw),
        render_mode=render_mode,
        image_size=image_size, render_size=render_size, camera=camera,
        max_episode_steps=max_episode_steps, framing=framing, perturb=perturb,
    )
