"""``train-slots``: train the stage-1 slot model (resumable)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from agents.cli.common import OnDevice, Progress, Training, given, overrides_of, prepare
from agents.slots.config import PRESETS, SlotConfig, preset
from agents.slots.train import train_slots

# ``preset`` is --preset, ``total_steps`` is --steps
SlotOverrides = overrides_of(SlotConfig, exclude=("preset", "total_steps"),
                             default=lambda name: f"the --preset's; cpu: "
                                                  f"{getattr(PRESETS['cpu'], name)}")


@dataclass(kw_only=True)
class Args(Training, Progress, OnDevice):
    """train the stage-1 slot model (resumable)"""

    data: str
    """training dataset folder (sandbox generate)"""
    val_data: str | None = None
    """validation dataset (default: hold out 10% of --data)"""
    preset: str = "cpu"
    """cpu, cpu-wide, cpu-cliport, cpu-isa, cpu-unsupervised, paper, paper-cliport"""
    out: str
    """run folder: checkpoint, logs, pictures"""
    steps: int | None = None
    """total steps (default: the preset's)"""
    val_every: int = 250
    """validate every N steps"""
    ckpt_every: int = 250
    """write a checkpoint every N steps"""
    max_episodes: int | None = None
    """use only the first N episodes"""
    max_minutes: float | None = None
    """stop (with a checkpoint) after this long"""
    slots: SlotOverrides = field(default_factory=SlotOverrides)  # type: ignore[valid-type]
    """slot config fields to change from the preset's, e.g. --slots.num-slots 8"""


def slot_config(args: Args) -> SlotConfig:
    """The preset's slot config with the flags' overrides (``--steps``: ``total_steps``)."""
    overrides = given(args.slots)
    if args.steps:
        overrides["total_steps"] = args.steps
    try:
        return preset(args.preset, **overrides)
    except (ValueError, TypeError) as exc:
        raise SystemExit(f"bad slot config: {exc}") from exc


def run(args: Args) -> int:
    device = prepare(args, "train-slots")
    cfg = slot_config(args)
    result = train_slots(cfg, args.data, args.out, args.val_data, args.val_every,
                         args.ckpt_every, max_episodes=args.max_episodes,
                         max_minutes=args.max_minutes, progress=not args.no_progress,
                         device=device)
    print(json.dumps({k: v for k, v in result.items()}, indent=2, default=str))
    return 0
