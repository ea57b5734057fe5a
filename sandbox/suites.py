"""Named evaluation grids: a fixed list of tasks, an episode count, and the figures a paper
reports for them, so a results table can put ours beside theirs.

Suites come from entry points, as tasks do: a package declares
``[project.entry-points."sandbox.suites"]`` pointing at a function that returns ``Suite``s
(this project's ``paper-control`` grid lives with its agents, in ``agents.suites``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sandbox.registry import UnknownNameError, named_entry_points

SUITE_GROUP = "sandbox.suites"


@dataclass(frozen=True)
class Suite:
    name: str
    tasks: tuple[str, ...]
    episodes: int
    description: str
    reference: dict[str, dict[str, float]] = field(default_factory=dict)
    """agent name -> task -> the paper's success rate in percent."""
    reference_source: str = ""


_suites: dict[str, Suite] | None = None


def suites() -> dict[str, Suite]:
    """All registered suites by name (loaded once from entry points)."""
    global _suites
    if _suites is None:
        _suites = named_entry_points(SUITE_GROUP, "suite")
    return _suites


def suite_names() -> list[str]:
    return sorted(suites())


def get_suite(name: str) -> Suite:
    table = suites()
    if name not in table:
        valid = ", ".join(suite_names()) or "none registered"
        raise UnknownNameError(f"unknown suite {name!r}; valid suites: {valid}")
    return table[name]
