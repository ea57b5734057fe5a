"""Slot-mask grids: camera frames, reconstructions, slot masks and per-slot renderings.

One column per frame of a clip; rows: the input, the reconstruction, the argmax slot masks in a
fixed palette (slot ``s`` has colour ``s`` in every picture), the ground-truth objects when
given, then one row per slot (the reconstruction times that slot's mask). Written as PNG.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from sandbox.atomic import atomic_path

PALETTE = np.array([
    [230, 25, 75], [60, 180, 75], [255, 225, 25], [0, 130, 200], [245, 130, 48],
    [145, 30, 180], [70, 240, 240], [240, 50, 230], [210, 245, 60], [250, 190, 212],
    [0, 128, 128], [220, 190, 255], [170, 110, 40], [255, 250, 200], [128, 0, 0],
], dtype=np.uint8)


def colour_labels(ids: np.ndarray) -> np.ndarray:
    """(..., H, W) integer ids -> (..., H, W, 3) palette colours (0 for negative ids)."""
    out = PALETTE[np.mod(ids, len(PALETTE))]
    out[ids < 0] = 0
    return out


def _label(img: np.ndarray, text: str) -> np.ndarray:
    pad = np.full((img.shape[0], 96, 3), 255, np.uint8)
    cv2.putText(pad, text, (4, img.shape[0] // 2 + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([pad, img], 1)


def slot_grid(frames: np.ndarray, recon: np.ndarray, masks: np.ndarray,
              labels: np.ndarray | None = None, scale: int = 2, title: str = "") -> np.ndarray:
    """``frames``/``recon`` (T, H, W, 3) in [0, 1] or uint8, ``masks`` (T, S, H, W) soft masks
    at image size, ``labels`` (T, H, W) object labels -> one RGB uint8 picture."""
    def u8(x):
        x = np.asarray(x)
        return x if x.dtype == np.uint8 else (np.clip(x, 0, 1) * 255).round().astype(np.uint8)

    frames, recon = u8(frames), u8(recon)
    t, s = masks.shape[:2]
    argmax = masks.argmax(1)
    rows = [("input", frames), ("reconstruction", recon),
            ("slot masks", (0.45 * frames + 0.55 * colour_labels(argmax)).astype(np.uint8))]
    if labels is not None:
        ids = np.where(labels == 0, -1, labels.astype(int))
        ids = np.where(labels == 255, 14, ids)
        rows.append(("true objects", colour_labels(ids)))
    for k in range(s):
        per = recon * masks[:, k, ..., None]
        rows.append((f"slot {k}", per.astype(np.uint8)))
    lines = []
    for name, imgs in rows:
        strip = np.concatenate([np.pad(im, ((1, 1), (1, 1), (0, 0)), constant_values=255)
                                for im in imgs], 1)
        strip = cv2.resize(strip, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        lines.append(_label(strip, name))
    pic = np.concatenate(lines, 0)
    if title:
        head = np.full((22, pic.shape[1], 3), 255, np.uint8)
        cv2.putText(head, title, (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1,
                    cv2.LINE_AA)
        pic = np.concatenate([head, pic], 0)
    return pic


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {path}")
    return path
