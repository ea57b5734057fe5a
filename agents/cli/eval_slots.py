"""``eval-slots``: score a slot checkpoint against ground-truth masks."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from agents.checkpoint import CheckpointError, check_framing
from agents.cli.common import Threads, prepare
from agents.slots.clips import EpisodeClips
from agents.slots.scoring import score
from agents.slots.train import load_model, validation_picture
from sandbox.atomic import write_text_atomic
from sandbox.dataset.reader import SandboxDataset


@dataclass(kw_only=True)
class Args(Threads):
    """score a slot checkpoint against ground-truth masks"""

    checkpoint: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="CHECKPOINT")]
    """slot model checkpoint folder"""
    data: str
    """dataset folder with masks"""
    clip_length: int | None = None
    """frames per clip (default: the config's)"""
    clips: int = 200
    """clips to score (spread evenly)"""
    json: str | None = None
    """also write the scores here"""
    picture: str | None = None
    """write a slot-mask picture of the first clip here"""


def run(args: Args) -> int:
    prepare(args, "eval-slots")
    try:
        model = load_model(args.checkpoint)
        check_framing(args.checkpoint, SandboxDataset(args.data))
    except (CheckpointError, ValueError) as exc:
        raise SystemExit(str(exc)) from exc
    length = args.clip_length or model.cfg.clip_length
    clips = EpisodeClips.load(args.data, model.cfg)
    windows = clips.windows(length)
    if not windows:
        raise SystemExit(f"no episode in {args.data} has {length} frames")
    idx = np.linspace(0, len(windows) - 1, min(args.clips, len(windows))).astype(int)
    windows = [windows[i] for i in idx]
    scores = score(model, clips, windows, length, seed=model.cfg.seed)
    scores.update(checkpoint=str(args.checkpoint), data=str(args.data), clip_length=length,
                  method=model.cfg.method)
    text = json.dumps(scores, indent=2)
    print(text)
    if args.json:
        write_text_atomic(Path(args.json), text + "\n")
    if args.picture:
        validation_picture(model, clips, windows[0], length, Path(args.picture),
                           f"{model.cfg.method}  FG-ARI {scores['fg_ari']:.3f}")
    return 0
