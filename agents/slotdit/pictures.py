"""Pictures of predictions: true frames above predicted frames, one column per time step."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from agents.slots.pictures import write_png


def prediction_strip(true: torch.Tensor, pred: torch.Tensor, path: str | Path,
                     title: str = "", every: int = 1, scale: int = 2) -> Path:
    """``true``/``pred`` (T, 3, H, W) in [0, 1] -> a two-row PNG (true on top)."""
    def row(x: torch.Tensor) -> np.ndarray:
        imgs = (x[::every].clamp(0, 1).permute(0, 2, 3, 1).numpy() * 255).astype(np.uint8)
        return np.concatenate([np.pad(i, ((1, 1), (1, 1), (0, 0)), constant_values=255)
                               for i in imgs], 1)

    pic = np.concatenate([row(true), row(pred)], 0)
    pic = cv2.resize(pic, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    if title:
        head = np.full((22, pic.shape[1], 3), 255, np.uint8)
        cv2.putText(head, title, (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1,
                    cv2.LINE_AA)
        pic = np.concatenate([head, pic], 0)
    return write_png(path, pic)
