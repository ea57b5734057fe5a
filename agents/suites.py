"""The evaluation grids of this project's paper, registered as ``sandbox.suites`` entry points.

``paper-control`` is the robot-control grid of SlotDiT (Plepi & Behnke): LanguageTable Block-4
and Block-8 x block-to-block (b2b), block-to-block-relative (b2bR) and
block-to-relative-location (b2R), and CLIPort put-block-in-bowl (the paper trains and reports
on seen colours; the unseen-colour cell has no paper figure). ``ood`` and ``ood-cliport`` run
an agent on its training task under every perturbation factor (``sandbox.perturb``) at levels
1 to 3 and write the robustness table and plot (``sandbox.robustness``).
"""

from __future__ import annotations

from sandbox.perturb import FACTORS
from sandbox.robustness import ood_tasks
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


OOD = Suite(
    name="ood",
    tasks=ood_tasks("lt-block4-b2b"),
    episodes=50,
    description="robustness on the LanguageTable agents' training task (Block-4 b2b): every "
                "perturbation factor at levels 1-3 beside the unperturbed task "
                "(`--factors` picks some)",
)

OOD_CLIPORT = Suite(
    name="ood-cliport",
    # action_latency needs an idle action; CLIPort's actions are whole pick-and-places
    tasks=ood_tasks("cliport-seen", [f for f in FACTORS if f != "action_latency"]),
    episodes=50,
    description="robustness on the CLIPort agents' training colours (cliport-seen): every "
                "factor that applies, at levels 1-3, beside the unperturbed task",
)


def suites() -> list[Suite]:
    """The paper's grids and the robustness grids (the ``sandbox.suites`` entry point
    ``paper``)."""
    return [PAPER_CONTROL, OOD, OOD_CLIPORT]
