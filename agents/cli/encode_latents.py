"""``encode-latents``: cache per-frame latents of a dataset."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from agents.checkpoint import CheckpointError
from agents.cli.common import OnDevice, Training, prepare
from agents.latents import Latents
from agents.slots.encode import encode_slots
from agents.slots.train import load_model
from agents.state_slots import state_slots


@dataclass(kw_only=True)
class Args(Training, OnDevice):
    """cache per-frame latents of a dataset: slots of a frozen slot model, or privileged state
    slots"""

    data: str
    """dataset folder"""
    out: str
    """latents file (.safetensors)"""
    slots: str | None = None
    """slot model checkpoint (omit with --state)"""
    state: bool = False
    """state slots instead of a slot model"""
    names_from: str | None = None
    """state latents whose object-name order (LanguageTable) or slot count (CLIPort) to reuse,
    e.g. for validation state slots"""
    encoding: Literal["recurrent", "fresh"] = "recurrent"
    """slots of each frame from the previous frame's (the slot model's transition) or afresh
    from the initial slots; an agent observes as its checkpoints' latents were encoded"""
    frame_stride: int = 1
    """keep every K-th frame of each episode (and its last), e.g. for a CLIPort predictor; the
    IDM's latents keep every frame"""
    rest_frames: int = 0
    """append N copies of each episode's last (settled) frame, after the stride, so that every
    episode gives training windows, also from its last pick-and-place (CLIPort's predictor);
    the IDM's latents keep none"""
    max_episodes: int | None = None
    """use only the first N episodes"""
    seed: int = 0
    """seed of the random draws of the slot model (its initial slots, per episode)"""


def check(args: Args) -> None:
    if args.state == bool(args.slots):
        raise SystemExit("give exactly one of --slots CHECKPOINT or --state")
    if args.frame_stride < 1 or args.rest_frames < 0:
        raise SystemExit(f"--frame-stride must be at least 1 (got {args.frame_stride}) and "
                         f"--rest-frames at least 0 (got {args.rest_frames})")
    if args.state and args.encoding != "recurrent":
        raise SystemExit("--encoding applies to a slot model's slots, not to --state")


def run(args: Args) -> int:
    device = prepare(args, "encode-latents")
    check(args)
    if args.state:
        like = Latents.load(args.names_from).spec if args.names_from else {}
        lat = state_slots(args.data, args.max_episodes, like.get("names"),
                          num_slots=like.get("num_slots"))
    else:
        try:
            model = load_model(args.slots)
        except CheckpointError as exc:
            raise SystemExit(str(exc)) from exc
        lat = encode_slots(model, args.data, args.slots, args.seed, args.max_episodes,
                           encoding=args.encoding, device=device)
    if args.frame_stride != 1:
        lat = lat.strided(args.frame_stride)
    if args.rest_frames:
        lat = lat.rested(args.rest_frames)
    path = lat.save(args.out)
    print(f"{lat.num_episodes} episodes, {len(lat.slots)} frames of "
          f"{tuple(lat.slots.shape[1:])} {lat.spec['representation']} latents -> {path}")
    return 0
