"""The put-block-in-bowl instruction, verbatim from the original (always "blocks", always "a")."""

from __future__ import annotations

from tasks.cliport.colors import COLORS

__all__ = ["DONE", "TEMPLATE", "instruction"]

TEMPLATE = "put the {pick} blocks in a {place} bowl"  # yes, "a orange bowl" (quirk 2)
DONE = "done placing blocks in bowls."  # task_completed_desc, shown once the goal is met


def instruction(block_color: str, bowl_color: str) -> str:
    """``instruction("green", "orange") == "put the green blocks in a orange bowl"``."""
    for name in (block_color, bowl_color):
        if name not in COLORS:
            raise ValueError(f"unknown colour {name!r}; valid: {', '.join(COLORS)}")
    return TEMPLATE.format(pick=block_color, place=bowl_color)
