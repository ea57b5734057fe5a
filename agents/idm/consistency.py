"""An IDM-consistency term for SlotDiT training: a frozen inverse dynamics model reads the
DiT's denoised slots, and its actions are compared with the actions really taken.

The diffusion loss weighs every slot direction alike, but the IDM reads only a few of them
(in the image slot model's latents, directions holding 9% of the variance carry 81% of what
it reads; ``bench/latent_directions.py``). This term puts the predictor's effort where the
agent needs it. For a training window it takes the DiT's estimate of the clean frames,
``x0 = sqrt(ab) x_k - sqrt(1 - ab) v``, maps it back to slot space, and feeds each consecutive
pair to the IDM. The error is taken in the IDM's standardised action units, against the
dataset's action between the two frames. Each pair is weighted by ``ab_t * ab_{t+1}``, the
signal fraction of both frames, so a pair counts fully when both frames are nearly clean (as
in sampling's last steps and against clean history) and hardly at all at pure noise. At pure
noise the estimate is the posterior mean, whose actions need not be the taken one. Pairs of
weight under ``MIN_WEIGHT``, and pairs of two frames the DiT was given clean (nothing to
denoise), are left out: they carry little, and the IDM takes about a third of a training
step even without them. Only the DiT learns; the IDM's weights stay as they are.

Not in SlotDiT (the paper trains the predictor and the IDM separately); a departure named as
such in the run's config (``train.idm``, ``train.idm_weight``). The trainer takes it as an
``agents.slotdit.auxiliary.AuxiliaryLoss`` (``IDMConsistency.from_config``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from agents import checkpoint as ckpt
from agents.idm.model import InverseDynamics
from agents.idm.train import load_idm
from agents.slotdit.auxiliary import TrainingBatch
from agents.slotdit.diffusion import Diffusion
from agents.slotdit.latent_norm import LatentNorm

# what an IDM's latents must share with the DiT's
SPEC_KEYS = ("representation", "names", "slot_checkpoint", "num_slots", "slot_dim")
MIN_WEIGHT = 0.25


class IDMConsistency:
    name = "idm_loss"

    def __init__(self, idm: InverseDynamics, weight: float = 0.1, folder: str | Path = "",
                 meta: dict[str, Any] | None = None) -> None:
        if idm.cfg.frames != 2:
            raise ValueError(f"the IDM-consistency term needs an IDM of 2 frames, this one "
                             f"reads {idm.cfg.frames}")
        self.idm = idm.eval().requires_grad_(False)
        self.weight, self.folder, self.meta = float(weight), str(folder), meta or {}
        self.norm: LatentNorm | None = None
        self.diffusion: Diffusion | None = None

    @classmethod
    def from_folder(cls, folder: str | Path, weight: float = 0.1) -> "IDMConsistency":
        """The frozen IDM in ``folder``, checked against the DiT's latents when bound."""
        meta = ckpt.read_config(folder, "idm")
        return cls(load_idm(folder), weight, folder, meta)

    @classmethod
    def from_config(cls, tcfg: Any) -> list["IDMConsistency"]:
        """The term a SlotDiT ``TrainConfig`` asks for (``idm``, ``idm_weight``), or none."""
        return [cls.from_folder(tcfg.idm, tcfg.idm_weight)] if tcfg.idm and tcfg.idm_weight > 0 \
            else []

    @classmethod
    def load(cls, folder: str | Path, spec: dict[str, Any], action_dim: int, norm: LatentNorm,
             diffusion: Diffusion) -> "IDMConsistency":
        """``from_folder`` bound to latents of ``spec`` on the CPU."""
        term = cls.from_folder(folder)
        term.bind(spec, action_dim, norm, diffusion, torch.device("cpu"))
        return term

    def bind(self, spec: dict[str, Any], action_dim: int, norm: LatentNorm,
             diffusion: Diffusion, device: torch.device) -> None:
        """Refuse the DiT's latents unless the IDM reads them: the same slot model (or state
        layout) and action size, and consecutive frame pairs; then take the run's latent map
        and diffusion, and move the IDM to ``device`` (``norm`` must already be there)."""
        what = f"--idm {self.folder}"
        ckpt.check_latents(what, self.meta, spec, SPEC_KEYS, "the DiT's latents")
        if self.meta.get("pairs", "consecutive") != "consecutive" or \
                spec.get("frame_stride", 1) != 1:
            raise ckpt.CheckpointError(
                f"{what} reads {self.meta.get('pairs')!r} pairs and the latents have frame "
                f"stride {spec.get('frame_stride', 1)}; the IDM-consistency term needs "
                f"consecutive frames (LanguageTable)")
        if self.idm.cfg.action_dim != action_dim:
            raise ckpt.CheckpointError(f"{what} predicts {self.idm.cfg.action_dim}-D "
                                       f"actions; the latents hold {action_dim}-D actions")
        self.norm, self.diffusion = norm, diffusion
        self.idm.to(device)

    def __call__(self, batch: TrainingBatch) -> torch.Tensor:
        return self.loss(batch.x0_pred, batch.k, batch.actions)

    def pair_weights(self, k: torch.Tensor) -> torch.Tensor:
        """(B, T) levels -> (B, T - 1) weights ``ab_t * ab_{t+1}``."""
        ab = self.diffusion.alpha_bar(k)
        return ab[:, :-1] * ab[:, 1:]

    def loss(self, x0_pred: torch.Tensor, k: torch.Tensor, actions: torch.Tensor
             ) -> torch.Tensor:
        """Denoised windows (B, T, S, D) in diffusion space at levels k (B, T), and the
        actions between their frames (B, T - 1, A) -> the weighted squared error of the IDM's
        standardised actions, summed over the pairs kept and divided by all B (T - 1)."""
        w = self.pair_weights(k)
        keep = (w >= MIN_WEIGHT) & ~((k[:, :-1] <= 0) & (k[:, 1:] <= 0))
        if not keep.any():
            return x0_pred.sum() * 0.0
        x = self.norm.decode(x0_pred)
        b, t = keep.nonzero(as_tuple=True)
        pairs = torch.stack([x[b, t], x[b, t + 1]], 1)                       # (P, 2, S, D)
        got = self.idm.normalised(pairs)[:, 0]
        want = self.idm.standardised(actions[b, t])
        err = ((got - want.to(got)) ** 2).mean(-1)
        return (w[b, t].to(err) * err).sum() / w.numel()
