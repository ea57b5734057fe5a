"""The latents file: per-frame latents of a dataset's episodes, for the predictor, the IDM and
the readout.

A ``Latents`` holds ``slots`` (N, S, D) float32 over all frames of all episodes, ``offsets``
(E + 1) episode boundaries, ``actions`` (N, A), ``effector`` (N, 2), per-episode instructions and
a ``spec`` saying what the slots are (``representation``: ``slots`` of a frozen slot model,
``agents.slots.encode``, or privileged ``state`` slots, ``agents.state_slots``), saved as one
safetensors file with JSON metadata.

Compact latents (``compacted``) hold each slot as its values along the first k principal
directions of a ``CompactMap`` (``spec["compact"]``: the map itself, with its sha256); their file
stores those values as int8 codes with a scale per direction, and the actions and effector
positions in float16, so that a training set of thousands of episodes can be committed. They
load as any latents (the codes decoded to float32 values).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from agents.compact_map import CompactMap, dequantize, quantize
from sandbox.atomic import atomic_path
from sandbox.dataset.reader import SandboxDataset


def latent_files(files: str | Path | list[str | Path]) -> list[str | Path]:
    """A latents path, or several, as a list (commands that train on several files)."""
    return [files] if isinstance(files, (str, Path)) else list(files)


def episode_offsets(lengths) -> torch.Tensor:
    """(E + 1,) int64 episode boundaries from the episodes' frame counts."""
    return torch.tensor(np.concatenate([[0], np.cumsum(lengths)]), dtype=torch.int64)


@dataclass
class Latents:
    slots: torch.Tensor                 # (N, S, D)
    offsets: torch.Tensor               # (E + 1,) int64
    actions: torch.Tensor               # (N, A)
    effector: torch.Tensor              # (N, 2)
    instructions: list[str]
    spec: dict[str, Any] = field(default_factory=dict)   # representation, source, checkpoint

    @property
    def num_episodes(self) -> int:
        return len(self.offsets) - 1

    def episode(self, e: int) -> slice:
        return slice(int(self.offsets[e]), int(self.offsets[e + 1]))

    def length(self, e: int) -> int:
        return int(self.offsets[e + 1] - self.offsets[e])

    def save(self, path: str | Path) -> Path:
        """One safetensors file; compact latents as int8 codes (``compact_map.quantize``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"instructions": json.dumps(self.instructions), "spec": json.dumps(self.spec)}
        if "compact" in self.spec:
            codes, scale = quantize(self.slots)
            tensors = {"codes": codes.contiguous(), "code_scale": scale,
                       "actions": self.actions.half().contiguous(),
                       "effector": self.effector.half().contiguous()}
        else:
            tensors = {"slots": self.slots.contiguous(), "actions": self.actions.contiguous(),
                       "effector": self.effector.contiguous()}
        with atomic_path(path) as tmp:
            save_file({**tensors, "offsets": self.offsets}, str(tmp), metadata=meta)
        return path

    def compacted(self, cmap: CompactMap) -> "Latents":
        """These latents as their values along ``cmap``'s kept directions, the map recorded in
        the spec (``spec["compact"]``)."""
        if "compact" in self.spec:
            raise ValueError("these latents are compact already")
        if self.slots.shape[-1] != cmap.dim:
            raise ValueError(f"the map takes slots of {cmap.dim} values, these have "
                             f"{self.slots.shape[-1]}")
        return Latents(cmap.encode(self.slots), self.offsets, self.actions, self.effector,
                       list(self.instructions),
                       {**self.spec, "slot_dim": cmap.k, "compact": cmap.to_spec()})

    @classmethod
    def load(cls, path: str | Path) -> "Latents":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no latents at {path}; make them with `python -m agents "
                                    f"encode-latents`")
        with safe_open(str(path), "pt") as f:
            meta = f.metadata() or {}
        if "instructions" not in meta:
            raise ValueError(f"{path} is not a latents file (no instructions in its metadata)")
        t = load_file(str(path))
        slots = dequantize(t["codes"], t["code_scale"]) if "codes" in t else t["slots"]
        return cls(slots, t["offsets"], t["actions"].float(), t["effector"].float(),
                   json.loads(meta["instructions"]), json.loads(meta.get("spec", "{}")))

    @classmethod
    def from_episodes(cls, slots: list[torch.Tensor], actions: list[torch.Tensor],
                      effector: list[torch.Tensor], instructions: list[str],
                      spec: dict[str, Any]) -> "Latents":
        """Latents from per-episode tensors (each (T_e, ...)), concatenated in order."""
        return cls(torch.cat(slots), episode_offsets([len(x) for x in slots]),
                   torch.cat(actions), torch.cat(effector), list(instructions), spec)

    def split(self, episodes: list[int]) -> "Latents":
        parts = [self.episode(e) for e in episodes]
        lengths = [p.stop - p.start for p in parts]
        offsets = episode_offsets(lengths)
        cat = lambda x: torch.cat([x[p] for p in parts])  # noqa: E731
        return Latents(cat(self.slots), offsets, cat(self.actions), cat(self.effector),
                       [self.instructions[e] for e in episodes], dict(self.spec))

    def held_out(self) -> tuple["Latents", "Latents"]:
        """(train, validation): the last 10% of the episodes (at least one) held out."""
        k = max(1, self.num_episodes // 10)
        return (self.split(list(range(self.num_episodes - k))),
                self.split(list(range(self.num_episodes - k, self.num_episodes))))

    def strided(self, stride: int) -> "Latents":
        """Every ``stride``-th frame of each episode from its first, and its last frame (the
        settled scene), with those rows' actions; the spec records ``frame_stride``. For a
        predictor that should look further ahead per generated frame (CLIPort's open loop)."""
        if stride < 1:
            raise ValueError(f"frame stride must be at least 1, got {stride}")
        spec = {**self.spec, "frame_stride": int(self.spec.get("frame_stride", 1)) * stride}
        return self._frames(lambda lo, hi: np.unique(np.r_[np.arange(lo, hi, stride), hi - 1]),
                            spec)

    def rested(self, frames: int) -> "Latents":
        """Each episode followed by ``frames`` copies of its last frame (the settled scene at
        rest, with that row's action); the spec records ``rest_frames``. Training windows only
        start where a whole window fits, so without them an episode shorter than a window
        gives none, and no window starts at the last pick-and-place of an episode: the very
        plan CLIPort's open loop makes from it."""
        if frames < 0:
            raise ValueError(f"rest frames must be at least 0, got {frames}")
        spec = {**self.spec, "rest_frames": int(self.spec.get("rest_frames", 0)) + frames}
        return self._frames(lambda lo, hi: np.r_[np.arange(lo, hi), np.full(frames, hi - 1)],
                            spec)

    def _frames(self, rows, spec: dict[str, Any]) -> "Latents":
        """The same episodes made of the rows ``rows(lo, hi)`` picks from each episode's
        global rows [lo, hi) (in order, repeats allowed), with ``spec``."""
        picked = [rows(int(self.offsets[e]), int(self.offsets[e + 1]))
                  for e in range(self.num_episodes)]
        idx = torch.as_tensor(np.concatenate(picked))
        return Latents(self.slots[idx], episode_offsets([len(p) for p in picked]),
                       self.actions[idx], self.effector[idx], list(self.instructions), spec)

    @classmethod
    def concat(cls, parts: list["Latents"]) -> "Latents":
        """The episodes of several latents files of one slot layout, in order; the first's
        spec."""
        shapes = {tuple(p.slots.shape[1:]) + tuple(p.actions.shape[1:]) for p in parts}
        if len(shapes) != 1:
            raise ValueError(f"latents of different layouts (slots, slot values, action "
                             f"values): {sorted(shapes)}")
        lengths = np.concatenate([np.diff(p.offsets.numpy()) for p in parts])
        offsets = episode_offsets(lengths)
        return Latents(torch.cat([p.slots for p in parts]), offsets,
                       torch.cat([p.actions for p in parts]),
                       torch.cat([p.effector for p in parts]),
                       [t for p in parts for t in p.instructions], dict(parts[0].spec))



def episode_rows(data: SandboxDataset, e: int) -> tuple[np.ndarray, np.ndarray]:
    """Episode ``e``'s actions (T, A) and effector positions (T, 2) from its table."""
    table = data.table(e)
    return (np.array(table["action"], np.float32).reshape(data.length(e), -1),
            np.array(table["state"], np.float32).reshape(data.length(e), -1)[:, :2].copy())

