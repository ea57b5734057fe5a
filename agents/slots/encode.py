"""Image-slot latents of a dataset: a frozen slot model run over every episode.

``encode_slots`` encodes frame by frame with the model's transition (``encoding="recurrent"``)
or each frame afresh from the initial slots (``"fresh"``, which does not drift over long
closed-loop episodes; the agent's observer encodes the same way,
``agents.control.observers.ImageObserver``), from a seeded initial sample per episode.

A model with slot-centric reference frames (``SlotConfig.reference_frames``) gives slots
``[appearance (slot_dim - 4), position (y, x), scale (y, x)]``: the last 4 values are the
slot's frame as Slot Attention computed it, unscaled, in grid units (-1 to 1 across the encoder
grid, so the image; scales in [MIN_SCALE, MAX_SCALE] of ``agents.slots.model``); the spec then
says so in ``slot_frame``. Any normalisation is the predictor's (``agents.slotdit``).
"""

from __future__ import annotations

from pathlib import Path

import torch
from tqdm import tqdm

from agents.checkpoint import check_framing
from agents.device import resolve
from agents.latents import Latents, episode_rows
from agents.slots.clips import EpisodeClips
from sandbox.dataset.reader import SandboxDataset

# How a frame's slots are found: from the previous frame's through the transition, or afresh.
ENCODINGS = ("recurrent", "fresh")
# What the last 4 values of a slot are, with reference frames (in the latents' spec).
SLOT_FRAME = "position (y, x), scale (y, x)"


@torch.no_grad()
def encode_slots(model, root: str | Path, checkpoint: str = "", seed: int = 0,
                 max_episodes: int | None = None, progress: bool = True,
                 encoding: str = "recurrent", device: str | torch.device = "cpu") -> Latents:
    """Slots of every frame from a frozen slot model (``agents.slots.model.SlotModel``),
    encoded on ``device`` (agents.device; the model is moved there and the slots come back
    to the CPU)."""
    if encoding not in ENCODINGS:
        raise ValueError(f"encoding must be one of {', '.join(ENCODINGS)}, got {encoding!r}")
    model.eval().to(resolve(device))
    dev = next(model.parameters()).device
    data = SandboxDataset(root)
    if checkpoint:
        check_framing(checkpoint, data)
    clips = EpisodeClips.load(root, model.cfg, max_episodes, progress)
    slots, actions, effector = [], [], []
    for e, frames in enumerate(tqdm(clips.frames, desc="encoding slots", unit="ep",
                                    disable=not progress)):
        gen = torch.Generator().manual_seed(seed * 1_000_003 + e)
        frames = frames.to(dev)
        if encoding == "fresh":       # every frame a one-frame clip
            out = model.encode(frames[:, None], generator=gen, preprocessed=True)[:, 0]
        else:
            out = model.encode(frames[None], generator=gen, preprocessed=True)[0]
        slots.append(out.cpu())
        a, s = episode_rows(data, e)
        actions.append(torch.from_numpy(a))
        effector.append(torch.from_numpy(s))
    spec = {"representation": "slots", "source": str(root), "slot_checkpoint": str(checkpoint),
            "num_slots": model.cfg.num_slots, "slot_dim": model.cfg.slot_dim,
            "method": model.cfg.method, "seed": seed, "encoding": encoding}
    if model.cfg.reference_frames:
        spec["slot_frame"] = SLOT_FRAME
    return Latents.from_episodes(slots, actions, effector, clips.instructions, spec)


