"""Imagined latents: SlotDiT's own plans on training data, paired with the actions that were
really taken, so the IDM can learn to read actions from predicted slots.

In closed loop the IDM sees (observed, f1), (f1, f2), ... where f1..f9 are SlotDiT's samples,
not encoded frames. A DiT's per-frame error (about 0.02 in slot MSE on the CPU presets) is far
above the motion between two frames that an IDM trained on true slots reads its action from,
so its per-step actions from plans are barely better than the mean action. ``imagine`` draws
``plans`` random start frames t of a latents file, rolls the predictor out ``horizon`` frames
from the slots at t, exactly as the agent does (one context frame, the same DDIM steps), and
stores each plan as a short episode: the observed frame, then the generated ones, with the
dataset's rows t .. t+horizon of actions and effector positions (the IDM pairs use a_t ..
a_{t+horizon-1}). The result is a ``Latents``; ``train-idm`` takes it beside the true latents.

Measured on Block-4 b2b with the image-slot cpu checkpoints (README, robot control): the IDM's
per-step error on plans fell to 0.71 of the mean action's (from 0.99), but closed-loop success
did not rise (5.0% against 10.0%), so the shipped agents keep the IDM trained on true slots.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from agents.device import resolve
from agents.latents import Latents
from agents.slotdit.predictor import load_predictor


def plan_starts(lat: Latents, plans: int, horizon: int, seed: int) -> np.ndarray:
    """(plans, 2) rows (episode, t) with t + horizon inside the episode, drawn uniformly over
    all such start frames (with replacement)."""
    rows = [(e, t) for e in range(lat.num_episodes) for t in range(lat.length(e) - horizon)]
    if not rows:
        raise ValueError(f"no episode has more than {horizon} frames to start a plan from")
    rng = np.random.default_rng(seed)
    return np.asarray(rows)[rng.integers(0, len(rows), plans)]


@torch.no_grad()
def imagine(lat: Latents, predictor, plans: int, horizon: int = 9, seed: int = 0,
            batch_size: int = 128, guidance_scale: float | None = None,
            predictor_dir: str = "", progress: bool = True) -> Latents:
    """``plans`` rollouts of ``predictor`` from frames of ``lat``, as a ``Latents`` of
    ``plans`` episodes of ``horizon + 1`` frames (see the module docstring)."""
    if plans < 1 or horizon < 1 or batch_size < 1:
        raise ValueError(f"need plans, horizon and batch_size >= 1, got {plans}, {horizon}, "
                         f"{batch_size}")
    starts = plan_starts(lat, plans, horizon, seed)
    first = torch.as_tensor(lat.offsets[starts[:, 0]] + starts[:, 1])       # global row of t
    steps = first[:, None] + torch.arange(horizon + 1)                      # (P, H + 1)
    actions = lat.actions[steps]
    effector = lat.effector[steps]
    texts = [lat.instructions[e] for e in starts[:, 0]]
    slots = []
    bar = tqdm(total=plans, desc="imagining plans", unit="plan", disable=not progress)
    for i in range(0, plans, batch_size):
        gen = torch.Generator().manual_seed(seed * 1_000_003 + i)
        ctx = lat.slots[first[i:i + batch_size]][:, None]                   # (B, 1, S, D)
        fut = predictor.rollout(ctx, horizon, texts[i:i + batch_size], guidance_scale, gen)
        slots.append(torch.cat([ctx, fut.to(ctx.dtype)], 1))
        bar.update(len(ctx))
    bar.close()
    slots_all = torch.cat(slots).flatten(0, 1)
    offsets = torch.arange(plans + 1, dtype=torch.int64) * (horizon + 1)
    spec = {**lat.spec, "imagined_by": str(predictor_dir), "plans": plans, "horizon": horizon,
            "imagine_seed": seed, "sampling_steps": predictor.diffusion.cfg.sampling_steps,
            "guidance_scale": guidance_scale}
    return Latents(slots_all, offsets, actions.flatten(0, 1), effector.flatten(0, 1), texts, spec)


def imagine_file(latents: str | Path, predictor_dir: str | Path, out: str | Path, plans: int,
                 horizon: int = 9, sampling_steps: int | None = 10, seed: int = 0,
                 batch_size: int = 128, progress: bool = True,
                 device: str | torch.device = "cpu") -> Latents:
    """``imagine`` on a latents file, the plans sampled on ``device`` (agents.device)."""
    lat = Latents.load(latents)
    predictor = load_predictor(predictor_dir, sampling_steps).to(resolve(device))
    source = predictor.spec.get("num_slots"), predictor.spec.get("slot_dim")
    if source != (None, None) and source != tuple(lat.slots.shape[1:]):
        raise ValueError(f"{predictor_dir} was trained on {source[0]} slots of {source[1]} "
                         f"values, {latents} holds {tuple(lat.slots.shape[1:])}")
    result = imagine(lat, predictor, plans, horizon, seed, batch_size,
                     predictor_dir=str(predictor_dir), progress=progress)
    result.spec["latents_file"] = str(latents)
    result.save(out)
    return result
