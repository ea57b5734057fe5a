"""The trained SlotDiT as the agent samples from it: the network, its diffusion, its text
encoder and its latent map, loaded from a checkpoint folder (``load_predictor``), with
``Predictor.rollout`` (future latents from observed ones and an instruction) and
``Predictor.text_evidence`` (how much better an instruction explains a plan than the null
caption). ``TextCache`` holds a frozen encoder's outputs for a set of instructions.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import torch

from agents import checkpoint as ckpt
from agents.slotdit.diffusion import Diffusion, DiffusionConfig
from agents.slotdit.latent_norm import LatentNorm
from agents.slotdit.model import DiTConfig, SlotDiT
from agents.slotdit.text import TextEncoder, make_text_encoder

KIND = "slotdit"


class TextCache:
    """Token states of every instruction, computed once by a frozen text encoder."""

    def __init__(self, encoder: TextEncoder, instructions: list[str]) -> None:
        if encoder.trainable:
            raise ValueError("TextCache needs a frozen text encoder (minilm or t5)")
        self.encoder = encoder
        unique = sorted(set(instructions))
        self.index = {t: i for i, t in enumerate(unique)}
        tokens, masks = [], []
        for i in range(0, len(unique), 64):
            tok, mask = encoder(unique[i:i + 64])
            tokens.append(tok)
            masks.append(mask)
        self.tokens = torch.cat(tokens) if tokens else torch.zeros(0)
        self.masks = torch.cat(masks) if masks else torch.zeros(0, dtype=torch.bool)

    def __call__(self, texts: list[str]) -> tuple[torch.Tensor, torch.Tensor]:
        missing = [t for t in texts if t not in self.index]
        if missing:
            tok, mask = self.encoder(missing)
            return self._merge(texts, dict(zip(missing, zip(tok, mask))))
        idx = torch.tensor([self.index[t] for t in texts])
        return self.tokens[idx], self.masks[idx]

    def _merge(self, texts, extra):
        rows = [extra[t] if t in extra else (self.tokens[self.index[t]], self.masks[self.index[t]])
                for t in texts]
        return torch.stack([r[0] for r in rows]), torch.stack([r[1] for r in rows])


@dataclass
class Predictor:
    """A trained SlotDiT with what it needs to sample: diffusion, text, latent map."""

    net: SlotDiT
    diffusion: Diffusion
    text: TextEncoder
    norm: LatentNorm
    spec: dict[str, Any]

    @property
    def device(self) -> torch.device:
        return next(self.net.parameters()).device

    def to(self, device: torch.device | str) -> "Predictor":
        """The network and the latent map moved to ``device`` (sampling runs there)."""
        self.net.to(device)
        self.norm = self.norm.to(device)
        return self

    @torch.no_grad()
    def rollout(self, context: torch.Tensor, horizon: int, instructions: list[str],
                guidance_scale: float | None = None, generator: torch.Generator | None = None,
                text_cache: TextCache | None = None) -> torch.Tensor:
        """Context latents (B, C, S, D) -> generated latents (B, horizon, S, D), sampled on
        the network's device and returned on the context's."""
        dev = self.device
        tok, mask = (text_cache or self.text)(instructions)
        out = self.diffusion.rollout(self.net, self.norm.encode(context.to(dev)), horizon,
                                     tok.to(dev), mask.to(dev), guidance_scale, generator)
        return self.norm.decode(out).to(context.device)

    @torch.no_grad()
    def text_evidence(self, context: torch.Tensor, futures: torch.Tensor,
                      instructions: list[str],
                      generator: torch.Generator | None = None) -> torch.Tensor:
        """Observed latents (B, C, S, D) and planned ones (B, H, S, D) -> (B,): how much better
        each instruction explains the plan's first window than the null caption does
        (``Diffusion.text_evidence``), on the CPU."""
        dev = self.device
        x = torch.cat([context, futures], 1)[:, : self.diffusion.cfg.window]
        observed = (torch.arange(x.shape[1]) < context.shape[1]).expand(x.shape[:2])
        tok, mask = self.text(instructions)
        return self.diffusion.text_evidence(self.net, self.norm.encode(x.to(dev)),
                                            observed.to(dev), tok.to(dev), mask.to(dev),
                                            generator=generator).cpu()


def save_predictor(folder: Path, net: SlotDiT, dcfg: DiffusionConfig, text: TextEncoder,
                   norm: LatentNorm, spec: dict[str, Any], **facts: Any) -> None:
    ckpt.save_weights(folder, net)
    ckpt.save_config(folder, KIND, asdict(net.cfg), diffusion=asdict(dcfg), text=text.config(),
                     latent_norm=norm.to_dict(), latents=spec, **facts)


def load_predictor(folder: str | Path, sampling_steps: int | None = None,
                   guidance: str | None = None, schedule: str | None = None) -> Predictor:
    """The SlotDiT predictor saved in ``folder``; the sampler's DDIM steps, guidance and
    schedule (None: the checkpoint's) may be overridden."""
    meta = ckpt.read_config(folder, KIND)
    with ckpt.config_errors(folder, "SlotDiT"):
        cfg = DiTConfig.from_dict(meta["config"])
        dcfg = DiffusionConfig(**meta["diffusion"])
        text = make_text_encoder(**meta["text"])
        norm = LatentNorm.from_config(meta, cfg.slot_dim)
    if sampling_steps is not None:
        dcfg = replace(dcfg, sampling_steps=sampling_steps)
    if guidance is not None:
        dcfg = replace(dcfg, guidance=guidance)
    if schedule is not None:
        dcfg = replace(dcfg, schedule=schedule)
    net = SlotDiT(cfg)
    ckpt.load_weights(folder, net)
    return Predictor(net.eval(), Diffusion(dcfg), text, norm, meta.get("latents", {}))
