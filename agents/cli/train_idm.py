"""``train-idm``: train the inverse dynamics model on cached latents."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Literal

from agents.cli.common import OnDevice, Progress, Training, prepare
from agents.idm.train import check_ahead, train_idm


@dataclass(kw_only=True)
class Args(Training, Progress, OnDevice):
    """train the inverse dynamics model on cached latents"""

    latents: list[str]
    """one or more latents files (e.g. true and imagined), sampled together"""
    val_latents: list[str] | None = None
    """validation latents (default: hold out 10%)"""
    init: str | None = None
    """an IDM checkpoint to fine-tune from"""
    out: str
    """run folder: checkpoint, logs"""
    steps: int = 3000
    """training steps"""
    batch_size: int = 64
    """frame pairs per step"""
    lr: float = 1e-4
    """learning rate"""
    val_every: int = 500
    """validate every N steps"""
    pairs: Literal["auto", "consecutive", "first_last", "first_ahead"] = "auto"
    """frame pairs: consecutive (LanguageTable), first and last of each pick-and-place
    (CLIPort), or its first and the frame --ahead later (what CLIPort's open-loop agent reads);
    auto picks by the action's size"""
    ahead: int | None = None
    """with --pairs first_ahead: frames from a pick-and-place's first to the second frame of
    its pair (the agent's plan reach, e.g. 54)"""
    max_minutes: float | None = None
    """stop (with a checkpoint) after this long"""


def run(args: Args) -> int:
    device = prepare(args, "train-idm")
    try:
        check_ahead(args.pairs, args.ahead)       # before the latents are read
    except ValueError as exc:
        raise SystemExit(f"--pairs / --ahead: {exc}") from exc
    result = train_idm(args.latents, args.out, None, args.steps, args.batch_size, args.lr,
                       val_latents=args.val_latents, val_every=args.val_every,
                       progress=not args.no_progress, max_minutes=args.max_minutes,
                       pairs=args.pairs, init=args.init, ahead=args.ahead, device=device)
    print(json.dumps(result, indent=2, default=str))
    return 0
