"""Episode videos of an image-slot agent: the camera frame, the slot masks of what it observed,
and the slot masks of what it predicted for that moment, side by side under labels.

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


TITLES = ("camera", "observed slots", "predicted slots")
MISSING = ("", "not observed", "no plan yet")
HEADER = 18          # pixels of the title strip above the panels


def side_by_side(frames: list[np.ndarray], *panels: list[np.ndarray | None],
                 titles: tuple[str, ...] = TITLES, missing: tuple[str, ...] = MISSING
                 ) -> list[np.ndarray]:
    """Each frame with the matching panel of every list beside it, scaled to its height, under
    a strip naming each panel (``titles``). Where a list has no panel for a frame (nothing was
    predicted before the first plan; the last frame is not observed, the episode being over),
    the frame is shown dimmed with the reason (``missing``) written on it."""
    out = []
    for i, frame in enumerate(frames):
        h = frame.shape[0]
        row = [frame]
        for k, plist in enumerate(panels, 1):
            p = plist[i] if i < len(plist) else None
            if p is None:
                ref = next((q for q in plist if q is not None), None)
                width = h if ref is None else int(round(ref.shape[1] * h / ref.shape[0]))
                row.append(_absent(frame, width, missing[k] if k < len(missing) else ""))
            else:
                width = int(round(p.shape[1] * h / p.shape[0]))
                row.append(cv2.resize(p, (width, h), interpolation=cv2.INTER_NEAREST))
        out.append(np.concatenate([_header([r.shape[1] for r in row], titles),
                                   np.concatenate(row, 1)], 0))
    return out


def _absent(frame: np.ndarray, width: int, note: str) -> np.ndarray:
    """The frame squeezed to ``width``, at a third of its brightness, with ``note`` on it."""
    h = frame.shape[0]
    panel = (cv2.resize(frame, (width, h), interpolation=cv2.INTER_AREA) // 3).astype(np.uint8)
    _text(panel, note, (4, h // 2))
    return panel


def _header(widths: list[int], titles: tuple[str, ...]) -> np.ndarray:
    """A dark strip with each panel's title at the left of its column."""
    strip = np.full((HEADER, sum(widths), 3), 24, np.uint8)
    x = 0
    for width, title in zip(widths, titles):
        _text(strip, title, (x + 4, HEADER - 5))
        x += width
    return strip


def _text(image: np.ndarray, text: str, origin: tuple[int, int]) -> None:
    cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (235, 235, 235), 1,
                cv2.LINE_AA)
