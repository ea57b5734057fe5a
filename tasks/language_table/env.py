"""``LanguageTable-v0``: the Gymnasium entry point for every block set and family."""

from __future__ import annotations

from collections.abc import Mapping

from sandbox.env import TabletopEnv
from sandbox.render import DEFAULT_FRAMING
from tasks.language_table.task import LanguageTableTask

IMAGE_SIZE = (180, 320)   # the original's observation frames
MAX_EPISODE_STEPS = 200  # the original's evaluation cap (it ran up to 201 steps; we stop at 200)


def make_env(blocks: str = "block4", task: str = "b2b", split: str = "train",
             render_mode: str | None = None, image_size: tuple[int, int] | None = IMAGE_SIZE,
             render_size: tuple[int, int] | None = None, camera: str | None = None,
             max_episode_steps: int = MAX_EPISODE_STEPS,
             framing: str = DEFAULT_FRAMING,
             perturb: Mapping[str, int] | None = None) -> TabletopEnv:
    """``perturb``: {factor: level} of ``sandbox.perturb.FACTORS``, e.g. {"lighting": 2}."""
    return TabletopEnv(
        LanguageTableTask(blocks=blocks, task=task, split=split),
        render_mode=render_mode, image_size=image_size, render_size=render_size,
        camera=camera, max_episode_steps=max_episode_steps, framing=framing, perturb=perturb,
    )
