"""``plot-success``: plot eval success rates against the predictor's training steps."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import tyro

from agents.curves import parse_point, plot_success


@dataclass(kw_only=True)
class Args:
    """plot eval success rates against the predictor's training steps"""

    curves: Annotated[list[str], tyro.conf.Positional,
                      tyro.conf.arg(metavar="LABEL=EVAL[@STEPS],...")]
    """label=comma-separated `sandbox eval` folders (@STEPS when the run predates its
    checkpoint record) or recorded results SUCCESSES/EPISODES@STEPS"""
    target: Annotated[tyro.conf.UseAppendAction[list[str]],
                      tyro.conf.arg(metavar="LABEL=PERCENT")] = field(default_factory=list)
    """a goal line for the curve LABEL (repeatable)"""
    title: str = ""
    """the plot's title"""
    out: str
    """PNG path"""


def curves_of(items: list[str]) -> dict[str, list]:
    curves = {}
    for item in items:
        label, folders = item.split("=", 1)
        points = []
        for f in folders.split(","):
            try:
                points.append(parse_point(f))
            except ValueError as exc:
                raise SystemExit(f"plot-success: {exc}") from None
        curves[label] = points
    return curves


def run(args: Args) -> int:
    for item in args.curves + args.target:
        if "=" not in item:
            raise SystemExit(f"expected LABEL=..., got {item!r}")
    curves, targets = curves_of(args.curves), {}
    for item in args.target:
        label, value = item.split("=", 1)
        if label not in curves:
            raise SystemExit(f"plot-success: --target {label!r} names no curve; the curves "
                             f"are {', '.join(map(repr, curves))}")
        targets[label] = float(value)
    print(plot_success(curves, args.out, targets, args.title))
    return 0
