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
from tasks.cliport.env import IMAGE_SIZE, make_env
from tasks.cliport.oracle import PutBlockInBowlOracle

if "PutBlockInBowl-v0" not in gym.registry:
    gym.register(id="PutBlockInBowl-v0", entry_point="tasks.cliport.env:make_env")

_DISTRIBUTION = {"seen": "seen-colors", "unseen": "unseen-colors", "full": "all-colors"}
FAMILY = "cliport"
# A planning agent's loop here: open loop, one plan per pick-and-place. The paper generates 70
# frames, its videos' length of one pick-and-place; the sandbox records 31-50 frames a
# pick-and-place (20 Hz of simulated time, median 40), so 50 future frames reach the settled
# place of the longest one.
AGENT_DEFAULTS = {"mode": "open", "horizon": 50, "execute": 1}


def _make_env(variant: str, split: str, **kwargs):
    return make_env(variant=variant, split=split, **kwargs)


def _make_oracle(env, seed: int) -> PutBlockInBowlOracle:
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
                family=FAMILY, image_size=IMAGE_SIZE, agent_defaults=AGENT_DEFAULTS,
            ))
    return specs
