"""LanguageTable instruction language: word lists, runtime samplers and the full enumeration.

Word lists and templates are those of ``language_table/environments/rewards/synonyms.py`` and
the per-family reward modules. Each ``sample_*`` function draws from a
``numpy.random.Generator`` in the original's draw order, one ``rng.choice`` per word slot.
``all_instructions`` reproduces the original's ``generate_all_instructions`` (duplicates
included), which uses full ``'<color> <shape>'`` names and each module's own verb list;
runtime sampling uses short synonyms and sometimes another verb list, so a sampled string is
not always in the enumeration (use ``family_vocabulary`` as the check).

Deviations: ``sample_separate_blocks`` draws everything from the given rng (the original uses
the global ``np.random`` for the group synonym, the 3-block choice and the template), and the
dead ``'rest of the blocks'`` phrase is never produced.
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Sequence

import numpy as np

# --- family names -------------------------------------------------------------------------

# Short key -> the original module name, in the original enumeration order.
FAMILY_NAMES: dict[str, str] = {
    "b2b": "block2block",
    "point": "point2block",
    "b2R": "block2relativelocation",
    "b2abs": "block2absolutelocation",
    "b2bR": "block2block_relative_location",
    "separate": "separate_blocks",
}

# --- shared word lists (synonyms.py) ------------------------------------------------------

PUSH_VERBS = ("push the", "move the", "slide the", "put the")
PREPOSITIONS = ("to the", "towards the", "close to the", "next to the")
POINT_PREPOSITIONS = (
    "point next to the",
    "point close to the",
    "point to the",
    "point at the",
    "move the arm next to the",
    "move the arm close to the",
    "move the arm to the",
    "move your arm next to the",
    "move your arm close to the",
    "move your arm to the",
    "move next to the",
    "move close to the",
    "move to the",
)

# --- block2relativelocation ---------------------------------------------------------------

B2R_VERBS = ("move the", "push the", "slide the")
# Dict order matters for the enumeration (unsorted); the reward samples from sorted keys.
B2R_DIRECTION_SYNONYMS: dict[str, tuple[str, ...]] = {
    "up": ("up", "upwards"),
    "down": ("down", "downwards"),
    "left": ("to the left", "left"),
    "right": ("to the right", "right"),
}
B2R_DIRECTIONS = (
    "up",
    "down",
    "left",
    "right",
    "diagonal_up_left",
    "diagonal_up_right",
    "diagonal_down_left",
    "diagonal_down_right",
)
DIAGONAL_PREPOSITIONS = (
    "%s and %s",
    "%s and then %s",
    "diagonally %s and %s",
    "%s and %s diagonally",
)
SLIGHTLY_SYNONYMS = ("slightly", "a bit", "a little", "a little bit", "somewhat")
NEAR_MODES = ("slightly_first", "prefix", "suffix")

# --- block2absolutelocation ---------------------------------------------------------------

B2ABS_VERBS = ("move the", "push the", "slide the")  # enumeration only; runtime uses PUSH_VERBS
LOCATION_SYNONYMS: dict[str, tuple[str, ...]] = {
    "top": ("top side", "top", "towards your base"),
    "top_left": ("top left of the board", "top left", "upper left corner", "top left corner"),
    "top_right": ("top right of the board", "top right", "upper right corner", "top right corner"),
    "center": ("middle of the board", "center of the board", "center", "middle"),
    "center_left": ("left side of the board", "center left", "left side"),
    "center_right": ("right side of the board", "center right", "right side"),
    "bottom": ("bottom side", "bottom"),
    "bottom_left": (
        "bottom left of the board",
        "bottom left",
        "lower left corner",
        "bottom left corner",
    ),
    "bottom_right": (
        "bottom right of the board",
        "bottom right",
        "lower right corner",
        "bottom right corner",
    ),
}

# --- block2block_relative_location --------------------------------------------------------

B2BR_VERBS = ("move the", "push the", "put the", "bring the", "slide the")  # enumeration only
B2BR_DIRECTION_SYNONYMS: dict[str, tuple[str, ...]] = {
    "up": ("above the", "to the top side of the", "to the top of the"),
    "down": ("below the", "to the bottom side of the", "to the bottom of the"),
    "left": ("just left of the", "to the left of the", "left of the", "to the left side of the"),
    "right": (
        "just right of the",
        "to the right of the",
        "right of the",
        "to the right side of the",
    ),
    "diagonal_up_left": (
        "to the top left side of the",
        "to the top left of the",
        "diagonally up and to the left of the",
    ),
    "diagonal_up_right": (
        "to the top right side of the",
        "to the top right of the",
        "diagonally up and to the right of the",
    ),
    "diagonal_down_left": (
        "to the bottom left side of the",
        "to the bottom left of the",
        "diagonally down and to the left of the",
    ),
    "diagonal_down_right": (
        "to the bottom right side of the",
        "to the bottom right of the",
        "diagonally down and to the right of the",
    ),
}

# --- separate_blocks ----------------------------------------------------------------------

SEPARATE_TEMPLATES = (
    "pull the %s apart from the %s",
    "move the %s away from the %s",
    "separate the %s from the %s",
)
GROUP_SYNONYMS = ("group", "clump", "group of blocks")


# --- block names --------------------------------------------------------------------------


def block_text(block: str) -> str:
    """``'red_moon'`` -> ``'red moon'``."""
    return " ".join(block.split("_"))


def block_synonyms(block: str, blocks_on_table: Sequence[str]) -> list[str]:
    """Names that pick out ``block`` uniquely among ``blocks_on_table``, in the original order."""
    color, shape = block.split("_")
    colors = Counter(b.split("_")[0] for b in blocks_on_table)
    shapes = Counter(b.split("_")[1] for b in blocks_on_table)
    synonyms = []
    if colors[color] == 1:
        synonyms.append(f"{color} block")
    if shapes[shape] == 1:
        synonyms.append(shape)
    synonyms.append(f"{color} {shape}")
    return synonyms


def _pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    return str(rng.choice(list(options)))


def _pick_block(rng: np.random.Generator, block: str, blocks_on_table: Sequence[str]) -> str:
    return _pick(rng, block_synonyms(block, blocks_on_table))


# --- runtime samplers ---------------------------------------------------------------------


def sample_block2block(
    rng: np.random.Generator, start: str, target: str, blocks_on_table: Sequence[str]
) -> str:
    """Draw order: verb, start synonym, target synonym, preposition."""
    verb = _pick(rng, PUSH_VERBS)
    start_syn = _pick_block(rng, start, blocks_on_table)
    target_syn = _pick_block(rng, target, blocks_on_table)
    prep = _pick(rng, PREPOSITIONS)
    return f"{verb} {start_syn} {prep} {target_syn}"


def sample_point2block(rng: np.random.Generator, block: str, blocks_on_table: Sequence[str]) -> str:
    """Draw order: block synonym, preposition."""
    block_syn = _pick_block(rng, block, blocks_on_table)
    prep = _pick(rng, POINT_PREPOSITIONS)
    return f"{prep} {block_syn}"


def sample_relative_direction(rng: np.random.Generator, direction: str) -> str:
    """Direction text for block2relativelocation; diagonals draw first, second, pattern."""
    if direction.startswith("diagonal"):
        _, first, second = direction.split("_")
        first_syn = _pick(rng, B2R_DIRECTION_SYNONYMS[first])
        second_syn = _pick(rng, B2R_DIRECTION_SYNONYMS[second])
        pattern = _pick(rng, DIAGONAL_PREPOSITIONS)
        return pattern % (first_syn, second_syn)
    return _pick(rng, B2R_DIRECTION_SYNONYMS[direction])


def sample_block2relativelocation(
    rng: np.random.Generator,
    block: str,
    direction: str,
    distance_mode: str,
    blocks_on_table: Sequence[str],
) -> str:
    """Draw order: verb, block synonym, direction text, then (near only) mode and 'slightly'."""
    verb = _pick(rng, B2R_VERBS)
    block_syn = _pick_block(rng, block, blocks_on_table)
    dir_text = sample_relative_direction(rng, direction)
    if distance_mode != "near":
        return f"{verb} {block_syn} {dir_text}"
    mode = _pick(rng, NEAR_MODES)
    if mode == "slightly_first":
        return f"slightly {verb} {block_syn} {dir_text}"
    slightly = _pick(rng, SLIGHTLY_SYNONYMS)
    if mode == "prefix":
        return f"{verb} {block_syn} {slightly} {dir_text}"
    return f"{verb} {block_syn} {dir_text} {slightly}"


def sample_block2absolutelocation(
    rng: np.random.Generator, block: str, location: str, blocks_on_table: Sequence[str]
) -> str:
    """Draw order: verb (PUSH_VERBS, as at runtime), block synonym, location synonym."""
    verb = _pick(rng, PUSH_VERBS)
    block_syn = _pick_block(rng, block, blocks_on_table)
    loc_syn = _pick(rng, LOCATION_SYNONYMS[location])
    return f"{verb} {block_syn} to the {loc_syn}"


def sample_block2block_relative_location(
    rng: np.random.Generator,
    block: str,
    target_block: str,
    direction: str,
    blocks_on_table: Sequence[str],
) -> str:
    """Draw order: verb (PUSH_VERBS), block synonym, target synonym, direction synonym."""
    verb = _pick(rng, PUSH_VERBS)
    block_syn = _pick_block(rng, block, blocks_on_table)
    target_syn = _pick_block(rng, target_block, blocks_on_table)
    dir_syn = _pick(rng, B2BR_DIRECTION_SYNONYMS[direction])
    return f"{verb} {block_syn} {dir_syn} {target_syn}"


def sample_separate_blocks(
    rng: np.random.Generator,
    block: str,
    avoid_blocks: Sequence[str],
    blocks_on_table: Sequence[str],
) -> str:
    """Draw order: block synonym, avoid synonyms, group synonym, (3 avoid) list-or-group, template.

    All draws use ``rng`` (the original draws the last three from the global ``np.random``).
    """
    if not avoid_blocks:
        raise ValueError("separate_blocks needs at least one block to avoid")
    block_syn = _pick_block(rng, block, blocks_on_table)
    avoid_syns = [_pick_block(rng, b, blocks_on_table) for b in avoid_blocks]
    group_syn = _pick(rng, GROUP_SYNONYMS)
    avoid_str = _avoid_string(avoid_syns, group_syn)
    if len(avoid_syns) == 3:
        avoid_str = _pick(rng, [avoid_str, group_syn])
    template = _pick(rng, SEPARATE_TEMPLATES)
    return template % (block_syn, avoid_str)


def _avoid_string(avoid_syns: Sequence[str], group_syn: str) -> str:
    """'X', 'X and Y', 'X, Y, and Z', or the group synonym for 4 or more."""
    if len(avoid_syns) == 1:
        return avoid_syns[0]
    if len(avoid_syns) == 2:
        return "%s and %s" % tuple(avoid_syns)
    if len(avoid_syns) == 3:
        return "%s, %s, and %s" % tuple(avoid_syns)
    return group_syn


# --- enumeration (generate_all_instructions) ----------------------------------------------


def _enumerate_block2block(texts: list[str]) -> list[str]:
    return [
        f"{verb} {a} {prep} {b}"
        for a, b in itertools.permutations(texts, 2)
        for verb in PUSH_VERBS
        for prep in PREPOSITIONS
    ]


def _enumerate_point2block(texts: list[str]) -> list[str]:
    return [f"{prep} {t}" for t in texts for prep in POINT_PREPOSITIONS]


def _enumerate_direction_texts(direction: str) -> list[str]:
    if not direction.startswith("diagonal"):
        return list(B2R_DIRECTION_SYNONYMS[direction])
    _, first, second = direction.split("_")
    return [
        pattern % (f, s)
        for f in B2R_DIRECTION_SYNONYMS[first]
        for s in B2R_DIRECTION_SYNONYMS[second]
        for pattern in DIAGONAL_PREPOSITIONS
    ]


def _enumerate_block2relativelocation(texts: list[str]) -> list[str]:
    out = []
    for t in texts:
        for verb in B2R_VERBS:
            for direction in B2R_DIRECTIONS:
                for d in _enumerate_direction_texts(direction):
                    out.append(f"slightly {verb} {t} {d}")
                    for sl in SLIGHTLY_SYNONYMS:
                        out.append(f"{verb} {t} {sl} {d}")
                        out.append(f"{verb} {t} {d} {sl}")
                    out.append(f"{verb} {t} {d}")
    return out


def _enumerate_block2absolutelocation(texts: list[str]) -> list[str]:
    return [
        f"{verb} {t} to the {syn}"
        for t in texts
        for syns in LOCATION_SYNONYMS.values()
        for syn in syns
        for verb in B2ABS_VERBS
    ]


def _enumerate_block2block_relative_location(texts: list[str]) -> list[str]:
    return [
        f"{verb} {a} {syn} {b}"
        for a, b in itertools.permutations(texts, 2)
        for verb in B2BR_VERBS
        for syns in B2BR_DIRECTION_SYNONYMS.values()
        for syn in syns
    ]


def _enumerate_separate_blocks(texts: list[str]) -> list[str]:
    """As the original: avoid lists are prefixes of the block list and may contain the block."""
    out = []
    for t in texts:
        for idx in range(1, len(texts)):
            avoid = texts[:idx]
            for group_syn in GROUP_SYNONYMS:
                avoid_str = _avoid_string(avoid, group_syn)
                for template in SEPARATE_TEMPLATES:
                    out.append(template % (t, avoid_str))
    return out


_ENUMERATORS = {
    "b2b": _enumerate_block2block,
    "point": _enumerate_point2block,
    "b2R": _enumerate_block2relativelocation,
    "b2abs": _enumerate_block2absolutelocation,
    "b2bR": _enumerate_block2block_relative_location,
    "separate": _enumerate_separate_blocks,
}


def _family_key(family: str) -> str:
    if family in FAMILY_NAMES:
        return family
    for short, long in FAMILY_NAMES.items():
        if family == long:
            return short
    raise KeyError(f"unknown family {family!r}; expected one of {sorted(FAMILY_NAMES)}")


def all_instructions(block_names: Sequence[str], family: str | None = None) -> list[str]:
    """The original's ``generate_all_instructions`` for a block set (duplicates kept).

    ``family`` is a short key or original module name; ``None`` concatenates all six families
    in the original order (b2b, point, b2R, b2abs, b2bR, separate).
    """
    texts = [block_text(b) for b in block_names]
    keys = list(FAMILY_NAMES) if family is None else [_family_key(family)]
    return [inst for key in keys for inst in _ENUMERATORS[key](texts)]


def vocabulary(instructions: Sequence[str]) -> set[str]:
    """Words of the instructions, split on single spaces as the original's ``vocab_size``."""
    return {word for inst in instructions for word in inst.split(" ")}


def _runtime_only_words(key: str, block_names: Sequence[str]) -> set[str]:
    """Words a runtime sample can use that the family's enumeration may lack.

    The short block synonyms bring 'block'; block2absolutelocation samples the 'put the' verb;
    separate_blocks lists any three avoid blocks (the enumeration only lists the first three
    of the block set), so any synonym's last word can carry the list comma.
    """
    words = {"block"}
    if key == "b2abs":
        words.add("put")
    if key == "separate":
        words |= {f"{name.split('_')[1]}," for name in block_names} | {"block,"}
    return words


def family_vocabulary(family: str, block_names: Sequence[str]) -> frozenset[str]:
    """Every word a runtime sample of ``family`` may contain for tables drawn from this set."""
    key = _family_key(family)
    enumerated = vocabulary(all_instructions(block_names, key))
    return frozenset(enumerated | _runtime_only_words(key, block_names))
