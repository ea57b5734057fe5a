"""CLIPort colours, pools per variant and split, split seeds, distractor colours, instruction."""

from __future__ import annotations

import random

import pytest

from tasks.cliport import colors
from tasks.cliport.colors import (COLORS, EVAL_COLORS, TRAIN_COLORS, color_pool,
                                  distractor_colors, split_seed)
from tasks.cliport.instructions import DONE, TEMPLATE, instruction

ORIGINAL_ORDER = ["blue", "red", "green", "orange", "yellow", "purple", "pink", "cyan",
                  "brown", "white", "gray"]


def test_palette_is_the_original_table_in_dict_order():
    assert list(COLORS) == ORIGINAL_ORDER
    assert COLORS["blue"] == pytest.approx((78 / 255, 121 / 255, 167 / 255))
    assert COLORS["gray"] == pytest.approx((186 / 255, 176 / 255, 172 / 255))
    assert COLORS["white"] == (1.0, 1.0, 1.0)
    assert all(0.0 <= v <= 1.0 for rgb in COLORS.values() for v in rgb)
    assert colors.rgba("red")[3] == 1.0
    assert TRAIN_COLORS == ("blue", "red", "green", "yellow", "brown", "gray", "cyan")
    assert EVAL_COLORS == ("blue", "red", "green", "orange", "purple", "pink", "white")
    assert set(TRAIN_COLORS) & set(EVAL_COLORS) == {"blue", "red", "green"}
    assert set(TRAIN_COLORS) | set(EVAL_COLORS) == set(COLORS)


def test_color_pools():
    for split in colors.SPLITS:
        assert color_pool("seen", split) == TRAIN_COLORS
        assert color_pool("full", split) == tuple(ORIGINAL_ORDER)
    assert color_pool("unseen", "train") == TRAIN_COLORS
    assert color_pool("unseen", "val") == EVAL_COLORS
    assert color_pool("unseen", "test") == EVAL_COLORS


def test_bad_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="seen, unseen, full"):
        color_pool("unseen-colors", "train")
    with pytest.raises(ValueError, match="train, val, test"):
        color_pool("seen", "eval")
    with pytest.raises(ValueError, match="train, val, test"):
        split_seed("valid", 0)
    with pytest.raises(ValueError, match="blue, red"):
        distractor_colors("blue", "teal")
    with pytest.raises(ValueError, match="valid"):
        instruction("blue", "teal")


def test_split_seeds_follow_demos_py():
    assert [split_seed("train", i) for i in range(4)] == [0, 2, 4, 6]
    assert [split_seed("val", i) for i in range(4)] == [1, 3, 5, 7]
    assert [split_seed("test", i) for i in range(4)] == [10001, 10003, 10005, 10007]
    for bad in (-1, 1.0, True):
        with pytest.raises(ValueError):
            split_seed("train", bad)


def test_distractor_colors_are_the_first_six_remaining_in_dict_order():
    # The reference's example: (blue, red) -> green, orange, yellow, purple, pink, cyan.
    assert distractor_colors("blue", "red") == ["green", "orange", "yellow", "purple", "pink",
                                                "cyan"]
    assert distractor_colors("red", "blue") == distractor_colors("blue", "red")
    assert distractor_colors("white", "gray") == ORIGINAL_ORDER[:6]
    for a in COLORS:
        for b in COLORS:
            if a != b:
                got = distractor_colors(a, b)
                assert got == [c for c in ORIGINAL_ORDER if c not in (a, b)][:6]
                assert len(got) == 6 and a not in got and b not in got


def test_the_pair_matches_the_original_random_sample_for_list_pools():
    # The original: random.seed(seed); random.sample(utils.TRAIN_COLORS, 2) (a list).
    for seed in range(50):
        random.seed(seed)
        original = random.sample(list(TRAIN_COLORS), 2)
        assert random.Random(seed).sample(color_pool("seen", "train"), 2) == original


def test_instruction_is_verbatim():
    assert TEMPLATE == "put the {pick} blocks in a {place} bowl"
    assert DONE == "done placing blocks in bowls."
    assert instruction("green", "orange") == "put the green blocks in a orange bowl"
    assert instruction("red", "blue") == "put the red blocks in a blue bowl"
