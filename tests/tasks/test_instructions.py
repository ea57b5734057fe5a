"""Instruction word lists, samplers and the enumeration counts of the original (reference §4.7)."""

from __future__ import annotations

import numpy as np
import pytest

from tasks.language_table import instructions as lang
from tasks.language_table.blocks import ALL_BLOCKS, BLOCK_SETS

BLOCK4 = BLOCK_SETS["block4"]
BLOCK8 = BLOCK_SETS["block8"]
FAMILY_ORDER = ["b2b", "point", "b2R", "b2abs", "b2bR", "separate"]

# mode: (total, unique, vocab, per-family counts in FAMILY_ORDER)
REFERENCE_COUNTS = {
    "block4": (12_652, 12_580, 57, [192, 52, 10_368, 372, 1_560, 108]),
    "block8": (30_264, 29_904, 60, [896, 104, 20_736, 744, 7_280, 504]),
    "nchoosek": (80_368, 78_496, 60, [3_840, 208, 41_472, 1_488, 31_200, 2_160]),
}


def test_block_sets_are_the_original_ones():
    assert len(ALL_BLOCKS) == 16
    assert list(BLOCK4) == ["red_moon", "blue_cube", "green_star", "yellow_pentagon"]
    assert list(BLOCK_SETS["nchoosek"]) == list(ALL_BLOCKS)


@pytest.mark.parametrize("mode", sorted(REFERENCE_COUNTS))
def test_enumeration_matches_reference_counts(mode):
    total, unique, vocab, per_family = REFERENCE_COUNTS[mode]
    blocks = BLOCK_SETS[mode]
    everything = lang.all_instructions(blocks)
    assert len(everything) == total
    assert len(set(everything)) == unique
    assert len(lang.vocabulary(everything)) == vocab
    assert [len(lang.all_instructions(blocks, f)) for f in FAMILY_ORDER] == per_family


def test_enumeration_concatenates_families_in_original_order():
    blocks = BLOCK4
    parts = [lang.all_instructions(blocks, f) for f in FAMILY_ORDER]
    assert lang.all_instructions(blocks) == [s for part in parts for s in part]
    # Long module names are accepted as well.
    assert lang.all_instructions(blocks, "separate_blocks") == parts[-1]
    with pytest.raises(KeyError):
        lang.all_instructions(blocks, "stack_blocks")


def test_enumeration_spot_checks():
    b2b = lang.all_instructions(BLOCK4, "b2b")
    assert b2b[0] == "push the red moon to the blue cube"
    b2abs = lang.all_instructions(BLOCK4, "b2abs")
    assert "move the red moon to the towards your base" in b2abs  # kept verbatim
    assert not any(s.startswith("put the") for s in b2abs)  # enumeration verbs only
    b2br = lang.all_instructions(BLOCK4, "b2bR")
    assert "bring the red moon diagonally up and to the left of the blue cube" in b2br
    b2r = lang.all_instructions(BLOCK4, "b2R")
    assert "slightly move the red moon up" == b2r[0]
    assert "push the green star diagonally down and right a little bit" in b2r


def test_separate_enumeration_keeps_original_duplicates():
    sep = lang.all_instructions(BLOCK4, "separate")
    # Avoid lists are prefixes of the block list, so the block itself may be "avoided",
    # and the group synonym loop repeats strings whose avoid list is short.
    assert "pull the red moon apart from the red moon" in sep
    assert sep.count("pull the blue cube apart from the red moon") == 3
    assert not any("rest of the blocks" in s for s in sep)
    sep8 = lang.all_instructions(BLOCK8, "separate")
    assert "move the red moon away from the group of blocks" in sep8
    assert not any("rest of the blocks" in s for s in sep8)


def test_block_synonyms_follow_table_contents():
    assert lang.block_synonyms("red_moon", BLOCK4) == ["red block", "moon", "red moon"]
    assert lang.block_synonyms("red_moon", BLOCK8) == ["red moon"]
    table = ["red_moon", "red_star", "blue_cube"]
    assert lang.block_synonyms("red_moon", table) == ["moon", "red moon"]
    assert lang.block_synonyms("blue_cube", table) == ["blue block", "cube", "blue cube"]
    assert lang.block_synonyms("red_star", ["red_star", "blue_star"]) == [
        "red block",
        "red star",
    ]


def test_block2block_draw_order():
    blocks = list(BLOCK4)
    got = lang.sample_block2block(np.random.default_rng(7), "red_moon", "green_star", blocks)
    rng = np.random.default_rng(7)
    verb = rng.choice(list(lang.PUSH_VERBS))
    start = rng.choice(["red block", "moon", "red moon"])
    target = rng.choice(["green block", "star", "green star"])
    prep = rng.choice(list(lang.PREPOSITIONS))
    assert got == f"{verb} {start} {prep} {target}"


def test_block2relativelocation_draw_order_diagonal_near():
    blocks = list(BLOCK8)
    for seed in range(30):
        got = lang.sample_block2relativelocation(
            np.random.default_rng(seed), "blue_cube", "diagonal_up_right", "near", blocks
        )
        rng = np.random.default_rng(seed)
        verb = rng.choice(list(lang.B2R_VERBS))
        block = rng.choice(["blue cube"])
        first = rng.choice(["up", "upwards"])
        second = rng.choice(["to the right", "right"])
        direction = rng.choice(list(lang.DIAGONAL_PREPOSITIONS)) % (first, second)
        mode = rng.choice(["slightly_first", "prefix", "suffix"])
        if mode == "slightly_first":
            expected = f"slightly {verb} {block} {direction}"
        elif mode == "prefix":
            expected = f"{verb} {block} {rng.choice(list(lang.SLIGHTLY_SYNONYMS))} {direction}"
        else:
            expected = f"{verb} {block} {direction} {rng.choice(list(lang.SLIGHTLY_SYNONYMS))}"
        assert got == expected


def test_block2relativelocation_far_has_no_slightly():
    for seed in range(50):
        s = lang.sample_block2relativelocation(
            np.random.default_rng(seed), "red_moon", "left", "far", list(BLOCK4)
        )
        assert not any(w in s.split(" ") for w in ("slightly", "bit", "little", "somewhat"))
        assert s.endswith("left")


def test_block2absolutelocation_uses_push_verbs_at_runtime():
    verbs = {
        lang.sample_block2absolutelocation(
            np.random.default_rng(seed), "red_moon", "top", list(BLOCK4)
        ).split(" ")[0]
        for seed in range(100)
    }
    assert verbs == {"push", "move", "slide", "put"}
    # 'towards your base' yields the original's odd phrase.
    phrases = {
        lang.sample_block2absolutelocation(np.random.default_rng(s), "red_moon", "top", BLOCK4)
        for s in range(100)
    }
    assert any(p.endswith("to the towards your base") for p in phrases)


def test_block2block_relative_location_draw_order():
    blocks = list(BLOCK4)
    got = lang.sample_block2block_relative_location(
        np.random.default_rng(3), "yellow_pentagon", "blue_cube", "diagonal_down_left", blocks
    )
    rng = np.random.default_rng(3)
    verb = rng.choice(list(lang.PUSH_VERBS))
    a = rng.choice(["yellow block", "pentagon", "yellow pentagon"])
    b = rng.choice(["blue block", "cube", "blue cube"])
    d = rng.choice(list(lang.B2BR_DIRECTION_SYNONYMS["diagonal_down_left"]))
    assert got == f"{verb} {a} {d} {b}"


def test_point2block_draw_order():
    got = lang.sample_point2block(np.random.default_rng(11), "green_star", list(BLOCK4))
    rng = np.random.default_rng(11)
    block = rng.choice(["green block", "star", "green star"])
    prep = rng.choice(list(lang.POINT_PREPOSITIONS))
    assert got == f"{prep} {block}"


def test_separate_avoid_strings():
    table = list(BLOCK8)
    one = lang.sample_separate_blocks(np.random.default_rng(0), "red_moon", ["blue_cube"], table)
    assert one.endswith("the blue cube")
    two = lang.sample_separate_blocks(
        np.random.default_rng(0), "red_moon", ["blue_cube", "green_star"], table
    )
    assert two.endswith("the blue cube and green star")
    four = lang.sample_separate_blocks(
        np.random.default_rng(0), "red_moon", list(BLOCK8[1:5]), table
    )
    assert four.split(" the ")[-1] in lang.GROUP_SYNONYMS
    # Three avoid blocks: the explicit list or a group synonym, drawn from the rng.
    three = ["blue_cube", "green_star", "yellow_star"]
    outs = [
        lang.sample_separate_blocks(np.random.default_rng(s), "red_moon", three, table)
        for s in range(60)
    ]
    explicit = [o for o in outs if o.endswith("the blue cube, green star, and yellow star")]
    grouped = [o for o in outs if o.endswith(tuple(f" the {g}" for g in lang.GROUP_SYNONYMS))]
    assert explicit and grouped
    assert len(explicit) + len(grouped) == len(outs)


def test_separate_never_says_rest_and_is_seeded():
    table = list(BLOCK4)
    for seed in range(100):
        args = ("red_moon", ["blue_cube", "green_star", "yellow_pentagon"], table)
        s = lang.sample_separate_blocks(np.random.default_rng(seed), *args)
        assert "rest" not in s.split(" ")
        assert s == lang.sample_separate_blocks(np.random.default_rng(seed), *args)
    with pytest.raises(ValueError):
        lang.sample_separate_blocks(np.random.default_rng(0), "red_moon", [], table)


def test_family_vocabulary_adds_only_runtime_words():
    for family in FAMILY_ORDER:
        enumerated = lang.vocabulary(lang.all_instructions(BLOCK4, family))
        extra = lang.family_vocabulary(family, BLOCK4) - enumerated
        expected = {"block"}
        if family == "b2abs":
            expected.add("put")
        if family == "separate":
            # BLOCK_4 enumerates "red moon, blue cube, and green star" only.
            expected |= {"block,", "star,", "pentagon,"}
        assert extra == expected, family
    assert "bring" in lang.family_vocabulary("b2bR", BLOCK4)
    assert "rest" not in lang.family_vocabulary("separate", BLOCK8)


def test_separate_runtime_lists_can_leave_the_enumeration():
    # Three avoid blocks that are not the first three of the set: a real runtime string
    # whose words "star," and "cube," the BLOCK_8 enumeration never produces.
    table = list(BLOCK8)
    avoid = ["yellow_star", "blue_cube", "red_pentagon"]
    outs = {
        lang.sample_separate_blocks(np.random.default_rng(s), "yellow_pentagon", avoid, table)
        for s in range(40)
    }
    listed = [o for o in outs if "yellow star, blue cube, and red pentagon" in o]
    assert listed
    enumerated = lang.vocabulary(lang.all_instructions(BLOCK8, "separate"))
    assert "star," not in enumerated and "cube," not in enumerated
    assert {"star,", "cube,"} <= lang.family_vocabulary("separate", BLOCK8)
