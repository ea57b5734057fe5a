"""CLIPort's colour palette, colour pools per variant and split, and the episode seeds.

Values and orders follow ``cliport/utils/utils.py`` (``COLORS``, ``TRAIN_COLORS``,
``EVAL_COLORS``) and ``cliport/demos.py`` (seeds). The ``full`` pool is all 11 colours in
``COLORS`` order; the original builds it by iterating a set, so its order (and hence the
sampled pair) depends on ``PYTHONHASHSEED`` (reference §8 quirk 3). Ours does not.
"""

from __future__ import annotations

__all__ = [
    "COLORS",
    "EVAL_COLORS",
    "N_DISTRACTORS",
    "SPLITS",
    "TRAIN_COLORS",
    "VARIANTS",
    "color_pool",
    "distractor_colors",
    "rgba",
    "split_seed",
]

_RGB_255: dict[str, tuple[int, int, int]] = {
    "blue": (78, 121, 167),
    "red": (255, 87, 89),
    "green": (89, 169, 79),
    "orange": (242, 142, 43),
    "yellow": (237, 201, 72),
    "purple": (176, 122, 161),
    "pink": (255, 157, 167),
    "cyan": (118, 183, 178),
    "brown": (156, 117, 95),
    "white": (255, 255, 255),
    "gray": (186, 176, 172),
}
# Name -> RGB in [0, 1], in the original dict order (the order defines the distractor colours).
COLORS: dict[str, tuple[float, float, float]] = {
    name: (r / 255.0, g / 255.0, b / 255.0) for name, (r, g, b) in _RGB_255.items()
}
TRAIN_COLORS: tuple[str, ...] = ("blue", "red", "green", "yellow", "brown", "gray", "cyan")
EVAL_COLORS: tuple[str, ...] = ("blue", "red", "green", "orange", "purple", "pink", "white")

VARIANTS = ("seen", "unseen", "full")
SPLITS = ("train", "val", "test")
N_DISTRACTORS = 6  # max_distractors in the original

_TEST_SEED_BASE = 10001


def _check(value: str, valid: tuple[str, ...], what: str) -> None:
    if value not in valid:
        raise ValueError(f"unknown {what} {value!r}; valid: {', '.join(valid)}")


def _check_color(name: str) -> None:
    _check(name, tuple(COLORS), "colour")


def rgba(name: str) -> tuple[float, float, float, float]:
    """``COLORS[name]`` with alpha 1 (the original always sets alpha 1)."""
    _check_color(name)
    return (*COLORS[name], 1.0)


def color_pool(variant: str, split: str) -> tuple[str, ...]:
    """The colours the (block, bowl) pair is drawn from.

    ``seen``: TRAIN_COLORS in every split. ``unseen``: TRAIN_COLORS for ``train``, EVAL_COLORS
    for ``val`` and ``test``. ``full``: all 11 colours in COLORS order (a fixed order, where
    the original's set iteration depends on the hash seed).
    """
    _check(variant, VARIANTS, "variant")
    _check(split, SPLITS, "split")
    if variant == "seen":
        return TRAIN_COLORS
    if variant == "unseen":
        return TRAIN_COLORS if split == "train" else EVAL_COLORS
    return tuple(COLORS)


def split_seed(split: str, index: int) -> int:
    """Seed of episode ``index`` (0-based) of a split, as ``cliport/demos.py``.

    train 0, 2, 4, ...; val 1, 3, 5, ...; test 10001, 10003, ...
    """
    _check(split, SPLITS, "split")
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise ValueError(f"episode index must be a non-negative int, got {index!r}")
    if split == "train":
        return 2 * index
    if split == "val":
        return 2 * index + 1
    return _TEST_SEED_BASE + 2 * index


def distractor_colors(block_color: str, bowl_color: str) -> list[str]:
    """Colours of distractors 0..5: the first 6 of COLORS without the pair, in dict order.

    As the original, the list ignores the variant's pool, so distractors can show colours
    the split never uses as targets.
    """
    _check_color(block_color)
    _check_color(bowl_color)
    remaining = [c for c in COLORS if c not in (block_color, bowl_color)]
    return remaining[:N_DISTRACTORS]
