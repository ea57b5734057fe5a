"""A readout-consistency term for SlotDiT training on image slots: a frozen object-state readout
reads where each object is in the DiT's denoised slots and in the true ones, and the two are
held together.

The diffusion loss weighs every slot direction alike, while an object's position lies in a
few directions that hold a small share of the slots' variance (``bench/latent_directions.py``);
the IDM-consistency term (``agents.idm.consistency``) weighs what the IDM reads of the
effector's motion, one action per frame pair. This term weighs where every object is, in every
frame of the window. For a training window it takes the DiT's estimate of the clean frames
(``x0``), maps it and the true frames back to slot space and reads both with the readout
(``agents.readout.model.StateReadout``). The error is the squared distance in centimetres
between the two readings of each slot's position, weighted by how surely the readout takes the
true slot for an object (``1 - p(none)``), so background slots count for little. Each frame is
weighted by ``ab_t``, its signal fraction; frames of weight under ``MIN_WEIGHT`` and frames the
DiT was given clean are left out. The target is the readout of the true slots, not the true
state: the term asks for slots that read as the true ones do, not for slots off the slot
model's manifold where the readout errs. Only the DiT learns.

Not in SlotDiT (the paper trains the predictor on the diffusion loss alone); a departure named
as such in the run's config (``train.readout``, ``train.readout_weight``). The trainer takes it
as an ``agents.slotdit.auxiliary.AuxiliaryLoss`` (``ReadoutConsistency.from_config``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from agents.readout.model import CM, StateReadout, load_readout, load_readout_of
from agents.slotdit.auxiliary import TrainingBatch
from agents.slotdit.diffusion import Diffusion
from agents.slotdit.latent_norm import LatentNorm

MIN_WEIGHT = 0.25


class ReadoutConsistency:
    name = "readout_loss"

    def __init__(self, readout: StateReadout, weight: float = 0.001, folder: str | Path = ""
                 ) -> None:
        self.readout = readout.eval().requires_grad_(False)
        self.weight, self.folder = float(weight), str(folder)
        self.norm: LatentNorm | None = None
        self.diffusion: Diffusion | None = None

    @classmethod
    def from_config(cls, tcfg: Any) -> list["ReadoutConsistency"]:
        """The term a SlotDiT ``TrainConfig`` asks for (``readout``, ``readout_weight``), or
        none; the readout is checked against the DiT's latents when bound."""
        if not (tcfg.readout and tcfg.readout_weight > 0):
            return []
        return [cls(load_readout(tcfg.readout)[0], tcfg.readout_weight, tcfg.readout)]

    @classmethod
    def load(cls, folder: str | Path, spec: dict[str, Any], norm: LatentNorm,
             diffusion: Diffusion) -> "ReadoutConsistency":
        """The readout in ``folder`` bound to latents of ``spec`` on the CPU."""
        term = cls(load_readout_of(folder, spec, "--readout", "the DiT's latents"), folder=folder)
        term.norm, term.diffusion = norm, diffusion
        return term

    def bind(self, spec: dict[str, Any], action_dim: int, norm: LatentNorm,
             diffusion: Diffusion, device: torch.device) -> None:
        """Refuse the DiT's latents unless they are image slots of the slot model the readout
        was trained on; take the run's latent map and diffusion; move to ``device``."""
        load_readout_of(self.folder, spec, "--readout", "the DiT's latents")
        self.norm, self.diffusion = norm, diffusion
        self.readout.to(device)

    def __call__(self, batch: TrainingBatch) -> torch.Tensor:
        return self.loss(batch.x0_pred, batch.x0, batch.k)

    def frame_weights(self, k: torch.Tensor) -> torch.Tensor:
        """(B, T) levels -> (B, T) weights ``ab_t``, 0 where a frame was given clean."""
        return torch.where(k > 0, self.diffusion.alpha_bar(k), torch.zeros(()))

    def loss(self, x0_pred: torch.Tensor, x0: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
        """Denoised and true windows (B, T, S, D) in diffusion space, levels k (B, T) -> the
        weighted squared distance (cm^2) of the readout's positions, summed over each kept
        frame's slots and divided by all B T frames."""
        w = self.frame_weights(k)
        keep = w >= MIN_WEIGHT
        if not keep.any():
            return x0_pred.sum() * 0.0
        got, _ = self.readout(self.norm.decode(x0_pred[keep]))                 # (F, S, 4)
        with torch.no_grad():
            want, logits = self.readout(self.norm.decode(x0[keep]))
            sure = 1.0 - logits.softmax(-1)[..., self.readout.none_index]      # (F, S)
        cm = CM.to(got)
        err = (((got[..., :2] - want[..., :2]) * cm) ** 2).sum(-1)            # (F, S)
        return (w[keep].to(err)[:, None] * sure.to(err) * err).sum() / w.numel()
