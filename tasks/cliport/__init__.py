"""CLIPort put-block-in-bowl (seen / unseen / full colour variants; train / val / test splits).

Named tasks: ``cliport-{seen|unseen|full}`` evaluate on the test split (for ``unseen`` that
means the eval colours), ``cliport-{variant}-{train|val|test}`` name a split explicitly. Episode
seeds follow the original scheme: train 2i, val 2i + 1, test 10001 + 2i (i = base seed +
episode index). The Gymnasium id is ``PutBlockInBowl-v0`` (``variant=``, ``split=``).
"""

from __future__ import annotations

from functools import partial

import gymnasium as gym

from sandbox.registry import TaskSpec
from tasks.cliport.colors import SPLITS, VARIANTS, split_seed

if "PutBlockInBowl-v0" not in gym.registry:
    gym.register(id="PutBlockInBowl-v0", entry_point="tasks.cliport.env:make_env")

_DISTRIBUTION = {"seen": "seen-colors", "unseen": "unseen-colors", "full": "all-colors"}


def _make_env(variant: str, split: str, **kwargs):
    from tasks.cliport.env import make_env

    return make_env(variant=variant, split=split, **kwargs)


def _make_oracle(env, seed: int):
    from tasks.cliport.oracle import PutBlockInBowlOracle

    return PutBlockInBowlOracle(env, seed=seed)


def _seed(split: str, base_seed: int, episode: int) -> int:
    return split_seed(split, base_seed + episode)


def task_specs() -> list[TaskSpec]:
    specs = []
    for variant in VARIANTS:
        for split in (None, *SPLITS):
            actual = split or "test"
            name = f"cliport-{variant}" if split is None else f"cliport-{variant}-{split}"
            specs.append(TaskSpec(
                name=name,
                make_env=partial(_make_env, variant, actual),
                make_oracle=_make_oracle,
                description=f"CLIPort put-block-in-bowl, {variant} colours, {actual} split",
                tags=("cliport", variant, f"split-{actual}", _DISTRIBUTION[variant]),
                episode_seed=partial(_seed, actual),
            ))
    return specs
