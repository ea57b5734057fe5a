"""Write RGB frames to an H.264 mp4 (PyAV, yuv420p), atomically, the same bytes for the same
frames in any process (one encoder thread, ``ENCODER_THREADS``).

The file is encoded under a temporary name in the target folder and renamed when complete, so
a reader never sees a half-written video. yuv420p needs even sizes: odd frames are padded by
repeating their last row or column. An optional caption band (e.g. the instruction) goes under
the picture.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Iterable, Sequence

import av
import cv2
import numpy as np

from sandbox.atomic import atomic_path

DEFAULT_FPS = 10
CODEC = "libx264"
PIX_FMT = "yuv420p"
ENCODER_THREADS = {"threads": "1"}
"""Encoder options that make a video's bytes a function of its frames alone: libx264 with
several threads encodes the same frames into different bytes depending on what the process did
before (measured: after rendering an episode), so one worker and N, a local run and a Ray
actor, would write different files. One thread per encoder; the workers run in parallel."""


def even_frame(frame: np.ndarray) -> np.ndarray:
    """``frame`` padded (edge-replicated) to even height and width."""
    h, w = frame.shape[:2]
    pad_h, pad_w = h % 2, w % 2
    if not (pad_h or pad_w):
        return frame
    return np.pad(frame, ((0, pad_h), (0, pad_w), (0, 0)), mode="edge")


def add_caption(frame: np.ndarray, text: str, band_height: int | None = None) -> np.ndarray:
    """``frame`` with a black band underneath holding ``text`` in white (shrunk to fit)."""
    h, w = frame.shape[:2]
    band_h = band_height or max(16, 2 * round(h * 0.06))
    band = np.zeros((band_h, w, 3), dtype=np.uint8)
    font, thickness, margin = cv2.FONT_HERSHEY_SIMPLEX, 1, 4
    scale = band_h / 40.0
    (tw, th), _ = cv2.getTextSize(text, font, scale, thickness)
    while tw > w - 2 * margin and scale > 0.3:  # shrink to fit, down to a legible minimum
        scale = max(0.3, min(scale * 0.95, scale * (w - 2 * margin) / tw))
        (tw, th), _ = cv2.getTextSize(text, font, scale, thickness)
    while text and tw > w - 2 * margin:  # still too wide at the smallest size: cut it
        text = text[:-4] + "..." if len(text) > 4 else ""
        (tw, th), _ = cv2.getTextSize(text, font, scale, thickness)
    cv2.putText(band, text, (margin, (band_h + th) // 2), font, scale, (255, 255, 255),
                thickness, cv2.LINE_AA)
    return np.concatenate([frame, band], axis=0)


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: int = DEFAULT_FPS,
                caption: str | None = None, crf: int = 23) -> Path:
    """Encode ``frames`` ((H, W, 3) uint8 RGB, all one size) to ``path``; returns the path."""
    path = Path(path)
    frames = list(frames) if not isinstance(frames, Sequence) else frames
    if len(frames) == 0:
        raise ValueError(f"no frames to write to {path}")
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    first = np.asarray(frames[0])
    if first.ndim != 3 or first.shape[2] != 3:
        raise ValueError(f"frames must be (H, W, 3) RGB, got shape {first.shape}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        with av.open(str(tmp), mode="w", format="mp4") as container:
            stream = None
            for i, frame in enumerate(frames):
                frame = np.asarray(frame)
                if frame.shape != first.shape:
                    raise ValueError(f"frame {i} has shape {frame.shape}, frame 0 {first.shape}")
                if caption:
                    frame = add_caption(frame, caption)
                frame = np.ascontiguousarray(even_frame(frame.astype(np.uint8, copy=False)))
                if stream is None:
                    stream = container.add_stream(CODEC, rate=Fraction(int(fps), 1))
                    stream.height, stream.width = frame.shape[:2]
                    stream.pix_fmt = PIX_FMT
                    stream.options = {"crf": str(crf), **ENCODER_THREADS}
                out = av.VideoFrame.from_ndarray(frame, format="rgb24")
                out.pts = i
                out.time_base = Fraction(1, int(fps))
                container.mux(stream.encode(out))
            container.mux(stream.encode(None))
    return path
