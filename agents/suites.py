"""The evaluation grids of this project's paper, registered as ``sandbox.suites`` entry points.

``paper-control`` is the robot-control grid of SlotDiT (Plepi & Behnke): LanguageTable Block-4
and Block-8 x block-to-block (b2b), block-to-block-relative (b2bR) and
block-to-relative-location (b2R), and CLIPort put-block-in-bowl (the paper trains and reports
on seen colours; the unseen-colour cell has no paper figure).
"""

from __future__ import annotations

from sandbox.suites import Suite

_LT = ("lt-block4-b2b", "lt-block4-b2bR", "lt-block4-b2R",
       "lt-block8-b2b", "lt-block8-b2bR", "lt-block8-b2R")
_PAPER_SLOTDIT = dict(zip(_LT, (74.5, 51.5, 59.0, 24.0, 17.0, 34.0)))
_PAPER_GT = dict(zip(_LT, (75.0, 72.5, 84.0, 55.0, 53.0, 69.0)))

PAPER_CONTROL = Suite(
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
)


def suites() -> list[Suite]:
    """The paper's grids (the ``sandbox.suites`` entry point ``paper``)."""
    return [PAPER_CONTROL]
