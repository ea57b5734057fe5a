"""``train-readout``: train the object-state readout of image slots (resumable)."""

from __future__ import annotations

import json
from dataclasses import dataclass

from agents.cli.common import Progress, Threads, Training, prepare
from agents.readout.train import train_readout


@dataclass(kw_only=True)
class Args(Training, Progress, Threads):
    """train the object-state readout of image slots (resumable)"""

    slots_latents: str
    """image-slot latents of a dataset"""
    state_latents: str
    """state latents of the same dataset"""
    val_slots_latents: str | None = None
    """validation image-slot latents"""
    val_state_latents: str | None = None
    """validation state latents of the same frames"""
    out: str
    """run folder: checkpoint, logs"""
    steps: int = 4000
    """training steps"""
    batch_size: int = 256
    """frames per step"""
    lr: float = 1e-3
    """learning rate"""
    val_every: int = 500
    """validate every N steps"""
    max_minutes: float | None = None
    """stop (with a checkpoint) after this long"""


def run(args: Args) -> int:
    prepare(args, "train-readout")
    try:
        result = train_readout(args.slots_latents, args.state_latents, args.out,
                               args.val_slots_latents, args.val_state_latents, args.steps,
                               args.batch_size, args.lr, val_every=args.val_every,
                               progress=not args.no_progress, max_minutes=args.max_minutes)
    except (ValueError, FileNotFoundError) as exc:
        raise SystemExit(f"train-readout: {exc}") from exc
    print(json.dumps(result, indent=2, default=str))
    return 0
