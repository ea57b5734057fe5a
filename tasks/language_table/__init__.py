"""LanguageTable pushing tasks (Block-4, Block-8, N_CHOOSE_K; six reward families).

Named tasks are ``lt-{block4|block8|nchoosek}-{family}`` plus ``lt-nchoosek-test-{family}``
(the held-out 10% of block combinations); the Gymnasium id is ``LanguageTable-v0``.
Training distribution: Block-4 with b2b. Unseen templates: b2bR, b2R. Unseen scenes:
Block-8 and the N_CHOOSE_K test combinations.
"""

from __future__ import annotations

from functools import partial

import gymnasium as gym

from sandbox.registry import TaskSpec
from sandbox.render import DEFAULT_FRAMING
from tasks.language_table.env import IMAGE_SIZE, make_env
from tasks.language_table.oracle import PushOracle

FAMILIES = ("b2b", "b2bR", "b2R", "b2abs", "separate", "point")
BLOCK_SET_NAMES = ("block4", "block8", "nchoosek")
FAMILY_TITLES = {"b2b": "block to block", "b2bR": "block to a side of a block",
                 "b2R": "block in a direction", "b2abs": "block to a board location",
                 "separate": "separate a block from its group", "point": "point at a block"}
TRAIN_FAMILIES = ("b2b",)
UNSEEN_TEMPLATE_FAMILIES = ("b2bR", "b2R")
FAMILY = "language_table"
AGENT_DEFAULTS = {"mode": "closed", "horizon": 9, "execute": 9}
"""A planning agent's loop here: closed loop, plans of 9 steps, all 9 executed (the paper's)."""


def distribution(blocks: str, family: str, split: str) -> tuple[str, ...]:
    """Where a task sits relative to the training distribution (Block-4, b2b)."""
    tags = []
    if blocks == "block8" or (blocks == "nchoosek" and split == "test"):
        tags.append("unseen-scene")
    if family in UNSEEN_TEMPLATE_FAMILIES:
        tags.append("unseen-template")
    if blocks == "block4" and family in TRAIN_FAMILIES:
        tags.append("train")
    return tuple(tags)


if "LanguageTable-v0" not in gym.registry:
    gym.register(id="LanguageTable-v0", entry_point="tasks.language_table.env:make_env")


def _make_env(blocks: str, family: str, split: str, **kwargs):
    return make_env(blocks=blocks, task=family, split=split, **kwargs)


def _make_oracle(env, seed: int, **options) -> PushOracle:
    return PushOracle(env, seed=seed, **options)


def task_specs() -> list[TaskSpec]:
    specs = []
    for blocks in BLOCK_SET_NAMES:
        splits = ("train", "test") if blocks == "nchoosek" else ("train",)
        for split in splits:
            for family in FAMILIES:
                name = f"lt-{blocks}-{family}" if split == "train" else f"lt-{blocks}-test-{family}"
                where = distribution(blocks, family, split)
                tags = ("language_table", blocks, family, f"split-{split}", *where)
                scenes = f"{blocks} {split} combinations" if blocks == "nchoosek" else blocks
                specs.append(TaskSpec(
                    name=name,
                    make_env=partial(_make_env, blocks, family, split),
                    make_oracle=_make_oracle, oracle_options=("speed", "clearance"),
                    description=f"LanguageTable {scenes}: {FAMILY_TITLES[family]}"
                                + (f" [{', '.join(where)}]" if where else ""),
                    tags=tags, family=FAMILY, image_size=IMAGE_SIZE,
                    framing=DEFAULT_FRAMING, agent_defaults=AGENT_DEFAULTS,
                ))
    return specs
