"""Named evaluation grids: a fixed list of tasks, an episode count, and the figures the paper
reports for them, so a results table can put ours beside theirs.

``paper-control`` is the robot-control grid of SlotDiT (Plepi & Behnke): LanguageTable Block-4
and Block-8 x block-to-block (b2b), block-to-block-relative (b2bR) and
block-to-relative-location (b2R), and CLIPort put-block-in-bowl (the paper trains and reports
on seen colours; the unseen-colour cell has no paper figure).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sandbox.registry import UnknownNameError


@dataclass(frozen=True)
class Suite:
    name: str
    tasks: tuple[str, ...]
    episodes: int
    description: str
    reference: dict[str, dict[str, float]] = field(default_factory=dict)
    """agent name -> task -> the paper's success rate in percent."""
    reference_source: str = ""


_LT = ("lt-block4-b2b", "lt-block4-b2bR", "lt-block4-b2R",
       "lt-block8-b2b", "lt-block8-b2bR", "lt-block8-b2R")
_PAPER_SLOTDIT = dict(zip(_LT, (74.5, 51.5, 59.0, 24.0, 17.0, 34.0)))
_PAPER_GT = dict(zip(_LT, (75.0, 72.5, 84.0, 55.0, 53.0, 69.0)))

SUITES = {
    "paper-control": Suite(
        name="paper-control",
        tasks=(*_LT, "cliport-seen", "cliport-unseen"),
        episodes=200,
        description="SlotDiT's robot-control grid: LanguageTable Block-4/8 x b2b, b2bR, b2R "
                    "(closed loop) and CLIPort put-block-in-bowl seen/unseen (open loop)",
        reference={
            "slotdit": {**_PAPER_SLOTDIT, "cliport-seen": 73.0},
            "gt-slots": {**_PAPER_GT, "cliport-seen": 87.0},
        },
        reference_source="SlotDiT (Plepi & Behnke, BMVC 2026), robot-control table",
    ),
}


def get_suite(name: str) -> Suite:
    if name not in SUITES:
        raise UnknownNameError(f"unknown suite {name!r}; valid suites: {', '.join(SUITES)}")
    return SUITES[name]
