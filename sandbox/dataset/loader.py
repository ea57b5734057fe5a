"""Fixed-length training clips from a generated dataset, as a PyTorch ``Dataset``.

``ClipDataset(root, clip_length=8)`` yields dicts with ``frames`` (T, 3, H, W) uint8,
``action`` (T, A) float32, ``state`` (T, S) float32, ``instruction`` (str), ``episode`` and
``start``; optionally ``object_states`` (T, n_objects, 4) and ``masks`` (T, H, W) uint8.
Sampling is ``strided`` (every ``stride``-th window of every episode, a fixed index space) or
``random`` (``clips_per_epoch`` windows drawn from episodes in proportion to their length;
item ``i`` of epoch ``e`` is deterministic given ``seed``). Frames are decoded from the mp4
around the clip only (the writer's 2-frame GOP makes seeks cheap); each worker process opens its
own files, so ``DataLoader(num_workers=N)`` scales.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from sandbox.dataset.reader import SandboxDataset


class ClipDataset(Dataset):
    def __init__(self, root: str | Path, clip_length: int = 8, frame_skip: int = 1,
                 size: tuple[int, int] | None = None, sampling: str = "strided",
                 stride: int | None = None, clips_per_epoch: int | None = None,
                 with_object_states: bool = False, with_masks: bool = False,
                 seed: int = 0) -> None:
        if clip_length <= 0 or frame_skip <= 0:
            raise ValueError(f"clip_length and frame_skip must be positive, got "
                             f"{clip_length}, {frame_skip}")
        if sampling not in ("strided", "random"):
            raise ValueError(f"unknown sampling {sampling!r}; valid: strided, random")
        self.root = Path(root)
        self.clip_length, self.frame_skip, self.size = clip_length, frame_skip, size
        self.sampling, self.seed, self.epoch = sampling, seed, 0
        self.with_object_states, self.with_masks = with_object_states, with_masks
        self._data: SandboxDataset | None = None
        self._pid = os.getpid()
        data = self.data
        span = (clip_length - 1) * frame_skip + 1
        self.lengths = np.array([data.length(e) for e in range(data.num_episodes)])
        self.valid = np.flatnonzero(self.lengths >= span)
        if len(self.valid) == 0:
            raise ValueError(f"no episode in {root} is {span} frames long "
                             f"(clip_length={clip_length}, frame_skip={frame_skip})")
        self.span = span
        if sampling == "strided":
            step = stride or clip_length
            self.windows = [(int(e), s) for e in self.valid
                            for s in range(0, int(self.lengths[e]) - span + 1, step)]
        else:
            self.clips_per_epoch = clips_per_epoch or int(len(self.valid))
            weights = (self.lengths[self.valid] - span + 1).astype(float)
            self.weights = weights / weights.sum()

    @property
    def data(self) -> SandboxDataset:
        # Opened lazily and reopened in a forked DataLoader worker: video decoders must not be
        # shared across processes (a forked copy of an open container can deadlock).
        if self._data is None or self._pid != os.getpid():
            self._data = SandboxDataset(self.root)
            self._pid = os.getpid()
        return self._data

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_data"] = None
        return state

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.windows) if self.sampling == "strided" else self.clips_per_epoch

    def window(self, index: int) -> tuple[int, int]:
        if self.sampling == "strided":
            return self.windows[index]
        rng = np.random.default_rng([self.seed, self.epoch, index])
        e = int(rng.choice(self.valid, p=self.weights))
        return e, int(rng.integers(0, self.lengths[e] - self.span + 1))

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not 0 <= index < len(self):
            raise IndexError(f"clip {index} out of range 0..{len(self) - 1}")
        e, start = self.window(index)
        rows = np.arange(start, start + self.span, self.frame_skip)
        data = self.data
        table = data.table(e)
        frames = data.frames(e, rows, size=self.size)
        item: dict[str, Any] = {
            "frames": torch.from_numpy(np.ascontiguousarray(frames.transpose(0, 3, 1, 2))),
            "action": torch.from_numpy(np.asarray(table["action"][rows], dtype=np.float32)),
            "state": torch.from_numpy(np.asarray(table["state"][rows], dtype=np.float32)),
            "instruction": data.instruction(e),
            "episode": e,
            "start": start,
        }
        if self.with_object_states:
            item["object_states"] = torch.from_numpy(data.object_states(e)[rows])
        if self.with_masks:
            masks = data.masks(e, rows)
            if self.size is not None:
                masks = np.stack([cv2.resize(m, self.size[::-1], interpolation=cv2.INTER_NEAREST)
                                  for m in masks])
            item["masks"] = torch.from_numpy(masks)
        return item


def collate_clips(items: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack tensors, keep instructions as a list of strings."""
    out: dict[str, Any] = {}
    for key in items[0]:
        values = [it[key] for it in items]
        out[key] = torch.stack(values) if isinstance(values[0], torch.Tensor) else values
    return out


def clip_loader(dataset: ClipDataset, batch_size: int = 8, num_workers: int = 0,
                shuffle: bool = False) -> torch.utils.data.DataLoader:
    """A DataLoader for clips. Workers are *spawned*: forking a process that has open video
    decoders (PyAV/FFmpeg threads) or OpenMP pools deadlocks the children."""
    extra: dict[str, Any] = {}
    if num_workers > 0:
        extra = {"multiprocessing_context": "spawn", "persistent_workers": True}
    return torch.utils.data.DataLoader(dataset, batch_size=batch_size, num_workers=num_workers,
                                       shuffle=shuffle, collate_fn=collate_clips, **extra)
