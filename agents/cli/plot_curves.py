"""``plot-curves``: plot a metric of several runs against minutes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import tyro

from agents.curves import plot_curves


@dataclass(kw_only=True)
class Args:
    """plot a metric of several runs against minutes"""

    runs: Annotated[list[str], tyro.conf.Positional, tyro.conf.arg(metavar="LABEL=RUN")]
    """label=run folder, one or more"""
    metric: str = "fg_ari"
    """the log's column to plot"""
    log: str = "val.csv"
    """val.csv or train.csv"""
    x: Literal["wall_s", "step"] = "wall_s"
    """the x axis: wall-clock time or training steps"""
    target: float | None = None
    """draw a goal line"""
    title: str = ""
    """the plot's title"""
    out: str
    """PNG path"""


def labelled(items: list[str]) -> dict[str, str]:
    runs = {}
    for item in items:
        if "=" not in item:
            raise SystemExit(f"runs are LABEL=FOLDER, got {item!r}")
        label, folder = item.split("=", 1)
        runs[label] = folder
    return runs


def run(args: Args) -> int:
    print(plot_curves(labelled(args.runs), args.metric, args.out, args.x, args.log, args.title,
                      args.target))
    return 0
