"""``eval-plans``: score a predictor's plans offline: LanguageTable's closed-loop plans against
the oracle's actions (``agents.control.plan_quality``), CLIPort's open-loop plans by the task's
own question (``agents.control.cliport_plan_quality``; chosen by the latents' layout)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from agents import cliport_state
from agents.checkpoint import CheckpointError
from agents.cli.common import OnDevice, prepare
from agents.control.cliport_plan_quality import (
    CAPTIONS,
    caption_errors,
    score_cliport_plans,
)
from agents.control.plan_quality import score_plans
from agents.idm.train import load_idm
from agents.latents import Latents
from agents.readout.model import load_readout_of
from agents.slotdit.predictor import load_predictor
from sandbox.atomic import write_text_atomic


@dataclass(kw_only=True)
class Args(OnDevice):
    """score a predictor's plans offline: the IDM's actions on them against the oracle's, on
    held-out latents"""

    predictor: str
    """SlotDiT checkpoint"""
    idm: str
    """IDM checkpoint"""
    latents: str
    """held-out latents (encode-latents)"""
    horizon: int | None = None
    """planned frames (default: 9; CLIPort: 50, the agent's)"""
    samples: int = 3
    """plans per start frame"""
    every: int = 9
    """start a plan every N frames of each episode"""
    sampling_steps: int = 10
    """DDIM steps"""
    guidance_scale: float | None = None
    """default: the checkpoint's"""
    guidance: str | None = None
    """what guidance drops: history+text or text (default: the checkpoint's)"""
    schedule: Literal["full", "pyramid"] | None = None
    """sampling order of the new frames (default: the checkpoint's, full)"""
    episodes: int | None = None
    """score the first N episodes of the latents only (default: all)"""
    candidates: int = 1
    """plans sampled per start; the one --select picks is scored"""
    select: Literal["medoid", "text"] = "medoid"
    """which candidate, as the agent's option: the medoid, or the plan the instruction
    explains best"""
    seed: int = 0
    """seed of the sampling noise"""
    readout: str | None = None
    """an object-state readout of the image slots: also score how far from the true places
    each planned frame puts the effector and the blocks (cm)"""
    captions: tuple[str, ...] = ("own",)
    """CLIPort: plan with these captions (own, swap: the colour words swapped, bowl / block:
    the bowl / block colour replaced by another one in the scene) and judge each plan by its
    caption and by the episode's"""
    text_evidence: bool = False
    """CLIPort: also the DiT's denoising error on the true future under each of --captions and
    the null caption"""
    json: str | None = None
    """also write the scores here"""


def run(args: Args) -> int:
    device = prepare(args, "eval-plans")
    try:
        predictor = load_predictor(args.predictor, args.sampling_steps, args.guidance,
                                   args.schedule).to(device)
        lat = Latents.load(args.latents)
        if lat.spec.get("layout") == cliport_state.LAYOUT:
            scores = _cliport(args, predictor, lat)
        else:
            readout = (load_readout_of(args.readout, lat.spec, "--readout", "the latents")
                       if args.readout else None)
            scores = score_plans(predictor, load_idm(args.idm), lat, args.horizon or 9,
                                 args.samples, args.every, args.guidance_scale, args.seed,
                                 readout=readout, episodes=args.episodes,
                                 candidates=args.candidates, select=args.select)
    except (CheckpointError, ValueError, FileNotFoundError) as exc:
        raise SystemExit(f"eval-plans: {exc}") from exc
    scores.update(predictor=args.predictor, idm=args.idm, latents=args.latents,
                  readout=args.readout,
                  sampling_steps=args.sampling_steps, guidance=args.guidance,
                  schedule=args.schedule, seed=args.seed, first_episodes=args.episodes)
    text = json.dumps(scores, indent=2)
    print(text)
    if args.json:
        write_text_atomic(Path(args.json), text + "\n")
    return 0


def _cliport(args: Args, predictor, lat: Latents) -> dict:
    """CLIPort's open-loop plans judged by the task's question, per caption variant."""
    unknown = sorted(set(args.captions) - set(CAPTIONS))
    if unknown or args.readout or args.candidates != 1:
        raise ValueError(f"CLIPort plans take --captions of {', '.join(CAPTIONS)} (got "
                         f"{unknown or list(args.captions)}), no --readout, no --candidates")
    idm = load_idm(args.idm)
    scores = score_cliport_plans(predictor, idm, lat, args.horizon or 50, args.samples,
                                 args.guidance_scale, args.seed, args.episodes,
                                 tuple(args.captions))
    if args.text_evidence:
        scores["text_evidence"] = caption_errors(predictor, idm, lat, args.horizon or 50,
                                                 tuple(args.captions), args.seed, args.episodes)
    return scores
