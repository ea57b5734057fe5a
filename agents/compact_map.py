"""The compact latent map: a fixed linear map of slot vectors (D values) to their first k
principal directions, and the 8-bit codes a compact latents file stores them in.

``CompactMap.fit`` finds the directions (PCA of the slot vectors of a training set, centred on
their mean); ``encode`` projects onto them and ``decode`` maps back, which is exact for every
vector in the span of the kept directions (the rest is what the map costs). The DiT and the IDM
are trained on the k values themselves, and an agent maps its slot model's slots the same way
(the map travels in the latents' ``spec["compact"]`` and so in every checkpoint trained on
them). ``quantize`` stores each kept direction in int8 with its own scale (its largest |value| is
127 steps); ``dequantize`` inverts it to within half a step.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

FIT_SAMPLE = 200_000
"""Slot vectors the principal directions are fitted on, drawn without replacement."""


@dataclass(frozen=True)
class CompactMap:
    mean: torch.Tensor          # (D,)
    components: torch.Tensor    # (k, D), orthonormal rows, by falling variance
    explained: torch.Tensor     # (k,) share of the total variance along each kept direction

    @property
    def k(self) -> int:
        return int(self.components.shape[0])

    @property
    def dim(self) -> int:
        return int(self.components.shape[1])

    @classmethod
    def fit(cls, slots: torch.Tensor, k: int, seed: int = 0) -> "CompactMap":
        """The first ``k`` principal directions of the slot vectors ``slots`` (..., D)."""
        x = slots.reshape(-1, slots.shape[-1]).double()
        if not 1 <= k <= x.shape[1]:
            raise ValueError(f"k must be between 1 and the slot size {x.shape[1]}, got {k}")
        if len(x) > FIT_SAMPLE:
            pick = np.random.default_rng(seed).choice(len(x), FIT_SAMPLE, replace=False)
            x = x[torch.as_tensor(np.sort(pick))]
        mean = x.mean(0)
        _, sv, vt = torch.linalg.svd(x - mean, full_matrices=False)
        var = sv ** 2
        signs = torch.where(vt[:k].sum(1, keepdim=True) < 0, -1.0, 1.0)   # a fixed sign each
        return cls(mean.float(), (vt[:k] * signs).float(), (var[:k] / var.sum()).float())

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """(..., D) slot vectors -> (..., k) values along the kept directions."""
        return (x.to(self.mean) - self.mean) @ self.components.T

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """(..., k) -> (..., D): the slot vectors the values stand for."""
        return z.to(self.mean) @ self.components + self.mean

    def to_spec(self) -> dict[str, Any]:
        """The map as JSON-ready data (exact: float32 values written as floats)."""
        data = {"k": self.k, "dim": self.dim, "explained": self.explained.tolist(),
                "explained_total": float(self.explained.sum()),
                "mean": self.mean.tolist(), "components": self.components.tolist()}
        return {**data, "sha256": _digest(data)}

    @classmethod
    def from_spec(cls, spec: dict[str, Any]) -> "CompactMap":
        data = {k: v for k, v in spec.items() if k != "sha256"}
        if "sha256" in spec and _digest(data) != spec["sha256"]:
            raise ValueError("the compact map's values do not match its sha256: the latents or "
                             "checkpoint that carries it was changed")
        return cls(torch.tensor(spec["mean"], dtype=torch.float32),
                   torch.tensor(spec["components"], dtype=torch.float32),
                   torch.tensor(spec["explained"], dtype=torch.float32))


def _digest(data: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def quantize(z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., k) float values -> (int8 codes of the same shape, (k,) float32 scales): value =
    code x scale to within half a step, each direction's largest |value| 127 steps."""
    scale = z.reshape(-1, z.shape[-1]).float().abs().amax(0).clamp(min=1e-8) / 127.0
    codes = torch.round(z.float() / scale).clamp(-127, 127).to(torch.int8)
    return codes, scale


def dequantize(codes: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return codes.float() * scale
