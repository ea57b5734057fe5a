"""The map between slot space and the space SlotDiT's diffusion runs in, fitted on the
training latents and stored in the checkpoint (``latent_norm`` in its config).

- ``scale``: one scalar, 1 / the latents' standard deviation, so the diffusion sees
  unit-variance data (the default, and every checkpoint before ``whiten`` existed, whose
  config holds only ``latent_scale``).
- ``whiten``: PCA whitening of the slot vectors (one mean and basis for all slots): each
  principal direction is scaled to unit variance. In the image slot model's latents one
  direction (what kind of object a slot holds) carries 81% of the variance and frame-to-frame
  motion about 1% of it, so under one scalar it looked as if the motion the IDM reads were
  a small signal beside the diffusion's unit noise. Measured, whitening did not help the
  image DiT: the IDM reads directions that one scalar already scales well, and whitening
  lifts the ones it does not read (README, *Whitening the latents*;
  ``bench/latent_directions.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import torch

KINDS = ("scale", "whiten")


@dataclass(frozen=True)
class LatentNorm:
    kind: str
    mean: torch.Tensor          # (D,)
    basis: torch.Tensor         # (D, D), column i the i-th direction
    gain: torch.Tensor          # (D,), what direction i is multiplied by

    @classmethod
    def scalar(cls, scale: float, dim: int) -> "LatentNorm":
        return cls("scale", torch.zeros(dim), torch.eye(dim), torch.full((dim,), float(scale)))

    @classmethod
    def fit(cls, slots: torch.Tensor, kind: str = "scale", gain: float = 1.0) -> "LatentNorm":
        """Fit on latents (..., D). ``gain`` multiplies the map: above 1 the data are larger
        against the diffusion's unit noise, so every noise level's SNR is gain² times higher
        (a shift of the noise schedule towards fine detail)."""
        if kind not in KINDS:
            raise ValueError(f"latent_norm must be one of {', '.join(KINDS)}, got {kind!r}")
        if not gain > 0:
            raise ValueError(f"latent_gain must be positive, got {gain}")
        flat = slots.reshape(-1, slots.shape[-1]).double()
        if kind == "scale":
            return cls.scalar(gain / float(flat.std().clamp(min=1e-6)), flat.shape[1])
        mean = flat.mean(0)
        var, basis = torch.linalg.eigh(torch.cov((flat - mean).T))      # ascending
        var, basis = var.flip(0).clamp(min=0), basis.flip(1)
        eps = 1e-8 * float(var.sum()) + 1e-12      # keeps constant directions finite
        return cls("whiten", mean.float(), basis.float(), (gain * (var + eps).rsqrt()).float())

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Slot space (..., D) -> diffusion space."""
        return ((x - self.mean) @ self.basis) * self.gain

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """Diffusion space (..., D) -> slot space."""
        return (z / self.gain) @ self.basis.T + self.mean

    def to(self, device: torch.device | str) -> "LatentNorm":
        """The same map with its tensors on ``device``."""
        return replace(self, mean=self.mean.to(device), basis=self.basis.to(device),
                       gain=self.gain.to(device))

    def to_dict(self) -> dict[str, Any]:
        if self.kind == "scale":
            return {"kind": "scale", "scale": float(self.gain[0])}
        return {"kind": self.kind, "mean": self.mean.tolist(), "basis": self.basis.tolist(),
                "gain": self.gain.tolist()}

    @classmethod
    def from_config(cls, meta: dict[str, Any], dim: int) -> "LatentNorm":
        """From a SlotDiT checkpoint's config: its ``latent_norm``, or the ``latent_scale`` of
        checkpoints written before it."""
        norm = meta.get("latent_norm")
        if norm is None:
            return cls.scalar(float(meta["latent_scale"]), dim)
        if norm.get("kind") not in KINDS:
            raise ValueError(f"latent_norm kind must be one of {', '.join(KINDS)}, got "
                             f"{norm.get('kind')!r}")
        if norm["kind"] == "scale":
            return cls.scalar(float(norm["scale"]), dim)
        out = cls("whiten", torch.tensor(norm["mean"]), torch.tensor(norm["basis"]),
                  torch.tensor(norm["gain"]))
        if out.mean.shape != (dim,) or out.basis.shape != (dim, dim) or out.gain.shape != (dim,):
            raise ValueError(f"latent_norm is for {tuple(out.mean.shape)}-D slots with a basis "
                             f"of {tuple(out.basis.shape)}; the DiT reads {dim}-D slots")
        return out
