"""A dataset's episodes held in memory at the slot model's input size, sampled as clips.

The slot model trains on short clips many times over; decoding the mp4 and PNG masks once and
keeping the cropped, resized frames (uint8) and labels makes a training step pure compute.
Preprocessing is the model's own (``model.preprocess``), so training and closed-loop encoding
see the same pixels. Clip ``i`` of a seeded sampler is the same on every run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from agents.slots.config import SlotConfig
from agents.slots.model import preprocess, preprocess_labels
from sandbox.dataset.reader import SandboxDataset


@dataclass
class EpisodeClips:
    frames: list[torch.Tensor]          # per episode (T, 3, h, w) uint8, preprocessed
    labels: list[torch.Tensor]          # per episode (T, h, w) uint8 object labels
    instructions: list[str]
    source: str

    @classmethod
    def load(cls, root: str | Path, cfg: SlotConfig, max_episodes: int | None = None,
             progress: bool = True) -> "EpisodeClips":
        data = SandboxDataset(root)
        n = data.num_episodes if max_episodes is None else min(max_episodes, data.num_episodes)
        if n == 0:
            raise ValueError(f"dataset {root} has no episodes")
        frames, labels, instr = [], [], []
        for e in tqdm(range(n), desc=f"loading {Path(root).name}", unit="ep", disable=not progress):
            raw = torch.from_numpy(np.ascontiguousarray(data.frames(e).transpose(0, 3, 1, 2)))
            x = preprocess(cfg, raw)
            frames.append((x * 255).round().to(torch.uint8))
            labels.append(preprocess_labels(cfg, torch.from_numpy(data.masks(e))))
            instr.append(data.instruction(e))
        data.close()
        return cls(frames, labels, instr, str(root))

    @property
    def num_frames(self) -> int:
        return sum(len(f) for f in self.frames)

    def windows(self, length: int, stride: int | None = None) -> list[tuple[int, int]]:
        """Every ``stride``-th window of ``length`` frames (a fixed validation set)."""
        step = stride or length
        return [(e, s) for e, f in enumerate(self.frames)
                for s in range(0, len(f) - length + 1, step)]

    def clip(self, e: int, start: int, length: int) -> tuple[torch.Tensor, torch.Tensor]:
        return self.frames[e][start:start + length], self.labels[e][start:start + length]

    def batch(self, windows: list[tuple[int, int]], length: int
              ) -> tuple[torch.Tensor, torch.Tensor]:
        pairs = [self.clip(e, s, length) for e, s in windows]
        return torch.stack([p[0] for p in pairs]), torch.stack([p[1] for p in pairs])

    def sample(self, rng: np.random.Generator, batch: int, length: int) -> list[tuple[int, int]]:
        """Random windows, episodes weighted by their number of windows."""
        counts = np.array([max(len(f) - length + 1, 0) for f in self.frames], dtype=float)
        if counts.sum() == 0:
            raise ValueError(f"no episode has {length} frames")
        es = rng.choice(len(counts), size=batch, p=counts / counts.sum())
        return [(int(e), int(rng.integers(0, counts[e]))) for e in es]
