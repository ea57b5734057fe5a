"""Optional loss terms the SlotDiT trainer adds to the diffusion loss (not in SlotDiT, which
trains the predictor on the diffusion loss alone; each is a departure recorded in the run's
config).

A term is built by the caller (e.g. ``agents.idm.consistency.IDMConsistency`` or
``agents.readout.consistency.ReadoutConsistency``) and handed to ``train_slotdit``, so the
predictor's trainer knows no IDM or readout: it binds each term to the run (the latents' spec,
the action size, the latent map, the diffusion and the device, where a term refuses latents it
cannot read), then adds ``weight * term(batch)`` to each step's loss and logs it as ``name``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import torch

from agents.slotdit.diffusion import Diffusion
from agents.slotdit.latent_norm import LatentNorm


@dataclass(frozen=True)
class TrainingBatch:
    """What a term sees of one training step, in diffusion space (``LatentNorm.encode``d)."""

    x0_pred: torch.Tensor     # (B, T, S, D) the DiT's estimate of the clean window
    x0: torch.Tensor          # (B, T, S, D) the true window
    k: torch.Tensor           # (B, T) each frame's noise level (<= 0: given clean)
    actions: torch.Tensor     # (B, T - 1, A) the dataset's action between consecutive frames


class AuxiliaryLoss(Protocol):
    name: str                 # the train.csv column, e.g. "idm_loss"
    weight: float             # the term's weight in the total loss

    def bind(self, spec: dict[str, Any], action_dim: int, norm: LatentNorm,
             diffusion: Diffusion, device: torch.device) -> None:
        """Check the run's latents and take its latent map and diffusion; move to device."""

    def __call__(self, batch: TrainingBatch) -> torch.Tensor: ...
