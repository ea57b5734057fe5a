"""``imagine-latents``: SlotDiT's plans from frames of a latents file, for the IDM."""

from __future__ import annotations

from dataclasses import dataclass

from agents.checkpoint import CheckpointError
from agents.cli.common import OnDevice, Progress, Training, prepare
from agents.idm.imagined import imagine_file


@dataclass(kw_only=True)
class Args(Training, Progress, OnDevice):
    """SlotDiT's plans from frames of a latents file, with the actions really taken, for
    training the IDM on predicted slots"""

    latents: str
    """true latents to start plans from"""
    predictor: str
    """a SlotDiT checkpoint folder"""
    out: str
    """imagined latents file (.safetensors)"""
    plans: int
    """plans to sample"""
    horizon: int = 9
    """frames per plan"""
    sampling_steps: int = 10
    """DDIM steps, as the agent will use"""
    batch_size: int = 128
    """plans sampled at once"""
    seed: int = 0
    """seed of the start frames and the sampling noise"""


def run(args: Args) -> int:
    device = prepare(args, "imagine-latents")
    try:
        lat = imagine_file(args.latents, args.predictor, args.out, args.plans, args.horizon,
                           args.sampling_steps, args.seed, args.batch_size,
                           progress=not args.no_progress, device=device)
    except (CheckpointError, ValueError, FileNotFoundError) as exc:
        raise SystemExit(str(exc)) from exc
    print(f"{lat.num_episodes} plans of {args.horizon} frames -> {args.out}")
    return 0
