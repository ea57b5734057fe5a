"""Episode videos of an image-slot agent: the camera frame, the slot masks of what it observed,
and the slot masks of what it predicted for that moment, side by side.

Slot ``s`` has palette colour ``s`` (``agents.slots.pictures``) in every panel, so a block that
keeps its slot keeps its colour; the masks are blended over the cropped camera frame.
"""

from __future__ import annotations

import cv2
import numpy as np
import torch

from agents.slots.model import crop_box
from agents.slots.pictures import colour_labels


@torch.no_grad()
def mask_panels(model, slots: torch.Tensor, frames: list[np.ndarray]) -> list[np.ndarray]:
    """Slots (N, S, D) and their N camera frames -> N panels (h, w, 3) uint8: the argmax slot
    of each pixel in its colour, over the model's crop of the frame."""
    _, masks = model.decoder(slots)                  # alpha masks only: no image decoder
    ids = masks.unflatten(-1, model.grid).argmax(1).numpy()       # (N, h, w)
    out = []
    for frame, lab in zip(frames, ids):
        y0, y1, x0, x1 = crop_box(model.cfg, *frame.shape[:2])
        crop = frame[y0:y1, x0:x1]
        colours = cv2.resize(colour_labels(lab).astype(np.uint8), crop.shape[1::-1],
                             interpolation=cv2.INTER_NEAREST)
        out.append((0.45 * crop + 0.55 * colours).astype(np.uint8))
    return out


def side_by_side(frames: list[np.ndarray], *panels: list[np.ndarray | None]) -> list[np.ndarray]:
    """Each frame with the matching panel of every list beside it, scaled to its height;
    missing panels are black."""
    out = []
    for i, frame in enumerate(frames):
        h = frame.shape[0]
        row = [frame]
        for plist in panels:
            p = plist[i] if i < len(plist) else None
            if p is None:
                ref = next((q for q in plist if q is not None), None)
                width = h if ref is None else int(round(ref.shape[1] * h / ref.shape[0]))
                row.append(np.zeros((h, width, 3), np.uint8))
            else:
                width = int(round(p.shape[1] * h / p.shape[0]))
                row.append(cv2.resize(p, (width, h), interpolation=cv2.INTER_NEAREST))
        out.append(np.concatenate(row, 1))
    return out
