"""``ship``: copy a trained run into assets/checkpoints with a manifest."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro

from agents.ship import ship


@dataclass(kw_only=True)
class Args:
    """copy a trained run into assets/checkpoints with a manifest"""

    run: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="RUN")]
    """the run folder to ship"""
    dest: str
    """e.g. assets/checkpoints/slots_lt_block4_wide"""
    scores: str | None = None
    """JSON file of scores to record"""
    command: tyro.conf.UseAppendAction[list[str]] = field(default_factory=list)
    """a reproducing command (repeatable)"""
    dtype: Literal["float32", "float16"] = "float32"
    """the weights' dtype in the shipped checkpoint"""
    notes: str = ""
    """notes for the manifest"""


def run(args: Args) -> int:
    scores = json.loads(Path(args.scores).read_text()) if args.scores else {}
    print(ship(args.run, args.dest, args.command, scores, args.dtype, args.notes))
    return 0
