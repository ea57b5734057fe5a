"""Scores of slot masks against ground-truth object masks, and of reconstructions.

All take per-pixel hard assignments: ``pred`` (T, H, W) slot ids (argmax of the masks) and
``true`` (T, H, W) object labels (0 background, objects 1..n and the robot, ``ROBOT_LABEL``).
- ``fg_ari``: adjusted Rand index over foreground pixels (per frame, or over the whole clip when
  given (T, H, W) with ``video=True``, which also punishes an object changing slot);
- ``best_overlap``: mean best overlap (mBO) and Hungarian-matched mIoU over objects;
- ``ownership``: per object, the slot that covers it best in most frames; the object is *owned*
  when that slot is the same in every frame, belongs to no other object and overlaps it with
  IoU >= 0.5 on average (the "each block in one slot" check);
- ``psnr`` and ``ssim`` of reconstructions or predictions.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment


def _ari(a: np.ndarray, b: np.ndarray) -> float:
    if a.size == 0:
        return float("nan")
    _, ai = np.unique(a, return_inverse=True)
    _, bi = np.unique(b, return_inverse=True)
    table = np.zeros((ai.max() + 1, bi.max() + 1), dtype=np.int64)
    np.add.at(table, (ai, bi), 1)
    comb = lambda x: (x * (x - 1) / 2.0).sum()  # noqa: E731
    n = a.size
    index = comb(table)
    ra, rb = comb(table.sum(1)), comb(table.sum(0))
    expected = ra * rb / max(n * (n - 1) / 2.0, 1.0)
    maximum = (ra + rb) / 2.0
    if maximum == expected:          # a single cluster on both sides: perfect agreement
        return 1.0
    return float((index - expected) / (maximum - expected))


def fg_ari(pred: np.ndarray, true: np.ndarray, video: bool = False) -> float:
    """Foreground ARI; per frame averaged over frames, or over the clip with ``video``."""
    if video:
        fg = true > 0
        return _ari(true[fg], pred[fg])
    scores = [_ari(t[t > 0], p[t > 0]) for p, t in zip(pred, true) if (t > 0).any()]
    return float(np.mean(scores)) if scores else float("nan")


def slot_ious(pred: np.ndarray, true: np.ndarray, objects: list[int], slots: int) -> np.ndarray:
    """IoU (len(objects), slots) of each object's label with each slot's argmax mask."""
    iou = np.zeros((len(objects), slots))
    for i, o in enumerate(objects):
        t = true == o
        for s in range(slots):
            p = pred == s
            union = (t | p).sum()
            iou[i, s] = (t & p).sum() / union if union else 0.0
    return iou


def best_overlap(pred: np.ndarray, true: np.ndarray, slots: int) -> tuple[float, float]:
    """(mBO, mIoU) over the foreground objects of a clip (T, H, W), space-time masks."""
    objects = [int(o) for o in np.unique(true) if o != 0]
    if not objects:
        return float("nan"), float("nan")
    iou = slot_ious(pred, true, objects, slots)
    rows, cols = linear_sum_assignment(-iou)
    return float(iou.max(1).mean()), float(iou[rows, cols].sum() / len(objects))


def ownership(pred: np.ndarray, true: np.ndarray, slots: int) -> dict[int, bool]:
    """For each foreground object of a clip: is it owned by one slot (see module doc)?"""
    objects = [int(o) for o in np.unique(true) if o != 0]
    best, ious = {}, {}
    for o in objects:
        per_frame = []
        for p, t in zip(pred, true):
            if not (t == o).any():
                continue
            per_frame.append(slot_ious(p, t, [o], slots)[0])
        per_frame = np.stack(per_frame)                         # (frames seen, S)
        choice = per_frame.argmax(1)
        best[o] = (int(np.bincount(choice, minlength=slots).argmax()),
                   bool((choice == choice[0]).all()))
        ious[o] = float(per_frame[:, best[o][0]].mean())
    owners = [best[o][0] for o in objects]
    return {o: best[o][1] and owners.count(best[o][0]) == 1 and ious[o] >= 0.5
            for o in objects}


def psnr(pred: np.ndarray, true: np.ndarray) -> float:
    """PSNR in dB of images in [0, 1]."""
    mse = float(np.mean((np.asarray(pred, float) - np.asarray(true, float)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(1.0 / mse)


def ssim(pred: torch.Tensor, true: torch.Tensor, window: int = 7, sigma: float = 1.5) -> float:
    """Mean SSIM (Gaussian window, per channel, constants for images in [0, 1]) of
    (N, 3, H, W) image batches."""
    pred, true = pred.float(), true.float()
    x = torch.arange(window, dtype=torch.float32) - (window - 1) / 2
    g = torch.exp(-x ** 2 / (2 * sigma ** 2))
    g = (g / g.sum())
    kernel = (g[:, None] * g[None, :]).expand(pred.shape[1], 1, window, window)

    def blur(img: torch.Tensor) -> torch.Tensor:
        return F.conv2d(img, kernel, groups=img.shape[1])

    c1, c2 = 0.01 ** 2, 0.03 ** 2
    mu_x, mu_y = blur(pred), blur(true)
    var_x = blur(pred * pred) - mu_x ** 2
    var_y = blur(true * true) - mu_y ** 2
    cov = blur(pred * true) - mu_x * mu_y
    s = ((2 * mu_x * mu_y + c1) * (2 * cov + c2)) / ((mu_x ** 2 + mu_y ** 2 + c1) *
                                                      (var_x + var_y + c2))
    return float(s.mean())
