"""Training for a wall-clock budget: several SlotDiTs at once on one machine (a GPU rented for
minutes), each step of each on its own batch, on a learning rate that follows the budget's
clock (a warmup, then a cosine to ``min_lr_ratio`` at the budget's end), EMA weights, and the
forward passes under bfloat16 autocast on a GPU. ``python -m agents burst`` scores the EMA
weights' plans and writes them as shards; ``import-burst`` makes a checkpoint of them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import torch
from tqdm import tqdm

from agents.latents import Latents
from agents.slotdit.diffusion import Diffusion, DiffusionConfig
from agents.slotdit.latent_norm import LatentNorm
from agents.slotdit.model import DiTConfig, SlotDiT
from agents.slotdit.model import preset as dit_preset
from agents.slotdit.predictor import Predictor, TextCache
from agents.slotdit.train import Stepper, TrainConfig, networks, training_windows


@dataclass(frozen=True)
class BurstConfig:
    sizes: tuple[str, ...] = ("384x8",)
    """DiT sizes trained together, each WIDTHxDEPTH (heads: width / 64); their float16 weights
    must come back from the device together (``check_return``: 384x8 alone, 30 M parameters,
    58 MiB; 256x8 and 384x8 together, 84 MiB, do not)"""
    preset: str = "cpu"
    """the DiT preset the sizes change"""
    budget_s: float = 480.0
    """wall seconds of training for all the sizes together"""
    batch_size: int = 256
    lr: float = 3e-4
    warmup_frac: float = 0.03
    """the share of the budget the learning rate warms up over"""
    min_lr_ratio: float = 0.1
    ema_decay: float = 0.999
    bf16: bool = True
    """bfloat16 autocast of the forward passes (on a GPU; the CPU trains in float32)"""
    seed: int = 0

    def __post_init__(self) -> None:
        for size in self.sizes:
            parse_size(size)
        if self.budget_s <= 0 or self.batch_size < 1:
            raise ValueError(f"budget_s must be > 0 and batch_size >= 1, got {self.budget_s}, "
                             f"{self.batch_size}")


def parse_size(size: str) -> tuple[int, int]:
    """``"256x8"`` -> (width 256, depth 8); the width a multiple of 32."""
    width, sep, depth = size.partition("x")
    if not (sep and width.isdigit() and depth.isdigit() and int(width) % 32 == 0
            and int(depth) >= 1):
        raise ValueError(f"a DiT size is WIDTHxDEPTH with the width a multiple of 32, e.g. "
                         f"256x8; got {size!r}")
    return int(width), int(depth)


def time_lr(cfg: BurstConfig, done: float) -> float:
    """The learning rate when a share ``done`` of the budget has passed."""
    if done < cfg.warmup_frac:
        return cfg.lr * max(done, 1e-3) / cfg.warmup_frac
    rest = min(1.0, (done - cfg.warmup_frac) / max(1e-9, 1.0 - cfg.warmup_frac))
    low = cfg.lr * cfg.min_lr_ratio
    return low + (cfg.lr - low) * 0.5 * (1.0 + math.cos(math.pi * rest))


RETURN_BYTES = 64 * 2**20 - 2**20
"""What the float16 EMA weights of a burst's models may take together: the device brings
back at most 64 MiB (8 files of 16 MiB), less room for the manifest and the shards' headers."""


def dit_configs(cfg: BurstConfig, train: Latents, text) -> dict[str, DiTConfig]:
    """Each size's DiT config on ``train``'s slots and ``text``'s features."""
    out = {}
    for size in cfg.sizes:
        width, depth = parse_size(size)
        dit = dit_preset(cfg.preset, hidden=width, depth=depth, heads=max(1, width // 64))
        out[size] = dit.with_(num_slots=train.slots.shape[1], slot_dim=train.slots.shape[2],
                              text_dim=text.dim, text_tokens=text.max_tokens)
    return out


def check_return(configs: dict[str, DiTConfig]) -> dict[str, int]:
    """The parameters of each size; ``ValueError`` naming the sizes' float16 megabytes where
    they would not come back from the device together (``RETURN_BYTES``)."""
    params = {size: sum(p.numel() for p in SlotDiT(c).parameters()) for size, c in
              configs.items()}
    if 2 * sum(params.values()) > RETURN_BYTES:
        sizes = ", ".join(f"{s} {2 * n / 2**20:.1f} MiB" for s, n in params.items())
        raise ValueError(f"the float16 weights of {sizes} would not come back from the device "
                         f"together (at most {RETURN_BYTES / 2**20:.0f} MiB); train fewer or "
                         f"smaller sizes (384x8 alone fits; 256x8 with 384x8 does not)")
    return params


@dataclass
class Trained:
    name: str
    ema: SlotDiT
    steps: int
    params: int


def train_together(cfg: BurstConfig, train: Latents, text, dcfg_of, dev: torch.device,
                   progress: bool = True) -> tuple[list[Trained], LatentNorm]:
    """Train every size of ``cfg`` on ``train`` for the budget, a step of each in turn;
    ``dcfg_of(window)`` gives the diffusion config. Returns the EMA models and the latent
    map."""
    norm = LatentNorm.fit(train.slots, "scale").to(dev)
    cache = TextCache(text, train.instructions)
    tcfg = TrainConfig(batch_size=cfg.batch_size, lr=cfg.lr, ema_decay=cfg.ema_decay,
                       seed=cfg.seed)
    start = time.monotonic()

    def rate(_step: int) -> float:
        return time_lr(cfg, (time.monotonic() - start) / cfg.budget_s)

    steppers = []
    for size, dit in dit_configs(cfg, train, text).items():
        net, ema = networks(dit, cfg.seed, None, None, dev)
        opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=0.0)
        steppers.append((size, Stepper(net, ema, opt, Diffusion(dcfg_of(dit.window)), norm,
                                       cache, train, training_windows(train, dit.window),
                                       torch.arange(dit.window), tcfg, (), dev, None, rate,
                                       cfg.bf16 and dev.type == "cuda")))
    steps = {size: 0 for size, _ in steppers}
    with tqdm(total=round(cfg.budget_s), unit="s", desc="burst", disable=not progress) as bar:
        while time.monotonic() - start < cfg.budget_s:
            for size, stepper in steppers:
                stepper.net.train()
                loss = stepper(steps[size])["loss"]
                steps[size] += 1
            bar.n = min(round(time.monotonic() - start), bar.total)
            bar.set_postfix(steps=steps[steppers[0][0]], loss=f"{loss:.4f}")
    return ([Trained(size, s.ema.eval(), steps[size], sum(p.numel() for p in s.net.parameters()))
             for size, s in steppers], norm)


def predictor_of(trained: Trained, dcfg: DiffusionConfig, text, norm: LatentNorm,
                 spec: dict[str, Any], sampling_steps: int = 10) -> Predictor:
    """The EMA model as a predictor, sampling with ``sampling_steps`` DDIM steps."""
    return Predictor(trained.ema, Diffusion(replace(dcfg, window=trained.ema.cfg.window,
                                                    sampling_steps=sampling_steps)),
                     text, norm, spec)
