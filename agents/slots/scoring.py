"""Score a slot model on clips: FG-ARI, mBO / mIoU, PSNR, temporal consistency, ownership.

Masks are the decoder's alpha masks, bilinearly upsampled to the model's input size and
argmaxed; ground truth is the sandbox's object labels at the same size (blocks, and the robot as
one object). Slots are initialised from a seeded generator, so a score is reproducible.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from agents.slots import metrics
from agents.slots.clips import EpisodeClips
from agents.slots.model import SlotModel


@torch.no_grad()
def run_clips(model: SlotModel, frames: torch.Tensor, seed: int = 0
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """Preprocessed uint8 clips (B, T, 3, h, w) -> reconstructions (B, T, 3, h, w) in [0, 1]
    and image-size masks (B, T, S, h, w), run on the model's device and returned on the CPU."""
    gen = torch.Generator().manual_seed(seed)
    device = next(model.parameters()).device
    slots = model.encode(frames.to(device), generator=gen, preprocessed=True)
    recon, masks = model.decode(slots)
    return recon.cpu(), model.masks_at_image_size(masks).cpu()


@torch.no_grad()
def score(model: SlotModel, clips: EpisodeClips, windows: list[tuple[int, int]],
          length: int, batch: int = 16, seed: int = 0) -> dict[str, Any]:
    was_training = model.training
    model.eval()
    rows: dict[str, list[float]] = {k: [] for k in
                                    ("fg_ari", "fg_ari_video", "mbo", "miou", "psnr")}
    owned, all_owned = [], []
    per_object: dict[str, list[bool]] = {}
    for i in range(0, len(windows), batch):
        frames, labels = clips.batch(windows[i:i + batch], length)
        recon, masks = run_clips(model, frames, seed + i)
        target = frames.float() / 255.0
        for b in range(frames.shape[0]):
            pred = masks[b].argmax(1).numpy()
            true = labels[b].numpy()
            rows["fg_ari"].append(metrics.fg_ari(pred, true))
            rows["fg_ari_video"].append(metrics.fg_ari(pred, true, video=True))
            mbo, miou = metrics.best_overlap(pred, true, model.cfg.num_slots)
            rows["mbo"].append(mbo)
            rows["miou"].append(miou)
            rows["psnr"].append(metrics.psnr(recon[b].numpy(), target[b].numpy()))
            own = metrics.ownership(pred, true, model.cfg.num_slots)
            owned += list(own.values())
            all_owned.append(all(own.values()))
            for o, ok in own.items():
                per_object.setdefault("robot" if o == 255 else f"object {o}", []).append(ok)
    if was_training:
        model.train()
    out: dict[str, Any] = {k: float(np.nanmean(v)) if v else float("nan") for k, v in rows.items()}
    out["objects_owned"] = float(np.mean(owned)) if owned else float("nan")
    out["clips_all_owned"] = float(np.mean(all_owned)) if all_owned else float("nan")
    out["owned_by_object"] = {k: float(np.mean(v)) for k, v in sorted(per_object.items())}
    out["clips"] = len(all_owned)
    return out
