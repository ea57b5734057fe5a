"""Per-episode sampling: counts, colours, names, determinism, hash-seed independence, resampling."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from tasks.cliport import episode, spawn
from tasks.cliport.colors import EVAL_COLORS, TRAIN_COLORS, distractor_colors, split_seed
from tasks.cliport.episode import sample_episode
from tasks.cliport.instructions import instruction

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def train_layouts():
    return [sample_episode(split_seed("train", i), "seen", "train") for i in range(2000)]


def test_same_seed_same_layout():
    for seed in (0, 1, 10001, 123456):
        a = sample_episode(seed, "unseen", "test")
        assert a == sample_episode(seed, "unseen", "test")
        assert hash(a) == hash(sample_episode(seed, "unseen", "test"))
    assert sample_episode(0, "seen", "train") != sample_episode(2, "seen", "train")


def test_layout_structure():
    for i in range(100):
        seed = split_seed("train", i)
        lay = sample_episode(seed, "seen", "train")
        assert 1 <= lay.n_blocks <= lay.n_bowls <= 3
        assert lay.max_steps == lay.n_blocks + 1
        assert [p.name for p in lay.target_bowls] == [f"bowl_target_{k}"
                                                       for k in range(lay.n_bowls)]
        assert [p.name for p in lay.target_blocks] == [f"block_target_{k}"
                                                        for k in range(lay.n_blocks)]
        assert len(lay.distractors) == 6
        assert [d.color for d in lay.distractors] == distractor_colors(lay.block_color,
                                                                       lay.bowl_color)
        for k, d in enumerate(lay.distractors):
            assert d.kind in ("block", "bowl") and d.name == f"{d.kind}_distractor_{k}"
        assert lay.block_color != lay.bowl_color
        assert lay.instruction == instruction(lay.block_color, lay.bowl_color)
        assert 8 <= len(lay.objects()) <= 12
        fixed = [name for _, name, _, _, _, is_fixed in lay.objects() if is_fixed]
        assert fixed == [p.name for p in lay.target_bowls]


def test_count_distribution(train_layouts):
    n = len(train_layouts)
    counts = Counter(lay.n_blocks for lay in train_layouts)
    for n_blocks, p in ((1, 11 / 18), (2, 5 / 18), (3, 2 / 18)):
        assert counts[n_blocks] / n == pytest.approx(p, abs=0.04)  # ~3.7 sigma at p = 11/18
    kinds = Counter(d.kind for i in range(300)
                    for d in sample_episode(i, "full", "train").distractors)
    assert kinds["block"] / sum(kinds.values()) == pytest.approx(0.5, abs=0.05)


def test_split_colour_pools():
    used = {"train": set(), "test": set(), "val": set()}
    for split in used:
        for i in range(300):
            lay = sample_episode(split_seed(split, i), "unseen", split)
            used[split] |= {lay.block_color, lay.bowl_color}
    assert used["train"] == set(TRAIN_COLORS)
    assert used["val"] == set(EVAL_COLORS) and used["test"] == set(EVAL_COLORS)
    for i in range(100):
        lay = sample_episode(split_seed("test", i), "seen", "test")
        assert {lay.block_color, lay.bowl_color} <= set(TRAIN_COLORS)


def test_layout_does_not_depend_on_variant():
    # Numpy decides the layout, Python random the colours (as the original: seen and full
    # runs with the same seeds gave identical layouts).
    for seed in range(20):
        a, b = sample_episode(seed, "seen", "train"), sample_episode(seed, "full", "train")
        assert a.target_bowls == b.target_bowls and a.target_blocks == b.target_blocks
        assert [(d.kind, d.xy) for d in a.distractors] == [(d.kind, d.xy) for d in b.distractors]


_PAIRS = """
import json
from tasks.cliport.episode import sample_episode
print(json.dumps([[l.block_color, l.bowl_color, l.target_bowls[0].xy]
                  for l in (sample_episode(s, "full", "train") for s in range(40))]))
"""


def test_full_variant_does_not_depend_on_the_hash_seed():
    outs = []
    for hash_seed in ("0", "1", "12345"):
        env = dict(os.environ, PYTHONHASHSEED=hash_seed)
        res = subprocess.run([sys.executable, "-c", _PAIRS], cwd=REPO, env=env,
                             capture_output=True, text=True, check=True)
        outs.append(json.loads(res.stdout))
    assert outs[0] == outs[1] == outs[2]
    here = [[l.block_color, l.bowl_color, list(l.target_bowls[0].xy)]
            for l in (sample_episode(s, "full", "train") for s in range(40))]
    assert outs[0] == here
    assert len({(a, b) for a, b, _ in here}) > 20  # and the pairs do vary with the seed


def test_unplaceable_layout_is_redrawn_with_a_derived_seed(monkeypatch):
    real = spawn.sample_pose
    calls = {"n": 0}

    def fail_once(occ, size, rng):
        calls["n"] += 1
        return None if calls["n"] == 1 else real(occ, size, rng)

    monkeypatch.setattr(spawn, "sample_pose", fail_once)
    lay = sample_episode(5, "seen", "train")
    assert lay.attempt == 1
    monkeypatch.setattr(spawn, "sample_pose", real)
    plain = sample_episode(5, "seen", "train")
    assert plain.attempt == 0
    assert (lay.block_color, lay.bowl_color) == (plain.block_color, plain.bowl_color)
    rng = np.random.default_rng((5, 1))
    assert lay.n_bowls == int(rng.integers(1, 4))

    monkeypatch.setattr(spawn, "sample_pose", lambda occ, size, rng: None)
    with pytest.raises(RuntimeError, match="no layout"):
        sample_episode(5, "seen", "train")


def test_crowded_layouts_are_redrawn_not_looped_forever(train_layouts):
    attempts = Counter(lay.attempt for lay in train_layouts)
    assert attempts[0] > 1950  # the original would hang on the rest (quirk 9)
    assert max(attempts) < 5


def test_bad_arguments():
    with pytest.raises(ValueError, match="seen, unseen, full"):
        sample_episode(0, "unseen-colors", "train")
    with pytest.raises(ValueError, match="train, val, test"):
        sample_episode(0, "seen", "eval")
    with pytest.raises(ValueError):
        sample_episode(-1, "seen", "train")
    assert episode.MAX_ATTEMPTS >= 10
