"""Inverse dynamics model: the slots of two frames -> the action between them.

SlotDiT's ``SingleSlotLatentAction``: slots (B, N, S, D) -> LayerNorm + Linear to the width,
a learned temporal position table shared by a frame's slots (flipped, so the newest frame has
index 0, as in the released code), ``N - 1`` learnable [ACT] tokens (zero-initialised, no
position) prepended, pre-norm Transformer encoder blocks (bias-free q/k/v, GELU MLP), and an
MLP head on the [ACT] outputs. Actions are standardised with the training set's mean and
standard deviation, kept as buffers, so ``forward`` returns actions in the dataset's units.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from agents.config import ConfigMixin


@dataclass(frozen=True)
class IDMConfig(ConfigMixin):
    slot_dim: int = 64
    num_slots: int = 7
    frames: int = 2
    action_dim: int = 2
    width: int = 256
    depth: int = 4
    heads: int = 8
    mlp: int = 512



class Block(nn.Module):
    """Pre-norm: ``y = x + Attn(LN(x))``, ``z = y + MLP(LN(y))``."""

    def __init__(self, width: int, heads: int, mlp: int) -> None:
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(width, eps=1e-6)
        self.qkv = nn.Linear(width, 3 * width, bias=False)
        self.out = nn.Linear(width, width)
        self.norm2 = nn.LayerNorm(width, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(width, mlp), nn.GELU(), nn.Linear(mlp, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, w = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(b, n, 3, self.heads, w // self.heads
                                               ).permute(2, 0, 3, 1, 4)
        a = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, w)
        x = x + self.out(a)
        return x + self.mlp(self.norm2(x))


class InverseDynamics(nn.Module):
    def __init__(self, cfg: IDMConfig) -> None:
        super().__init__()
        self.cfg = cfg
        # which frame pairs it was trained on (``load_idm`` fills it from the checkpoint); the
        # agents check what they feed it against this
        self.pairing: dict[str, Any] = {"pairs": None, "ahead": None}
        w = cfg.width
        self.slot_in = nn.Sequential(nn.LayerNorm(cfg.slot_dim), nn.Linear(cfg.slot_dim, w))
        self.time = nn.Parameter(torch.randn(cfg.frames, w) * w ** -0.5)
        self.act = nn.Parameter(torch.zeros(cfg.frames - 1, w))
        self.blocks = nn.ModuleList(Block(w, cfg.heads, cfg.mlp) for _ in range(cfg.depth))
        self.head = nn.Sequential(nn.Linear(w, cfg.mlp), nn.GELU(),
                                  nn.Linear(cfg.mlp, cfg.action_dim))
        self.register_buffer("action_mean", torch.zeros(cfg.action_dim))
        self.register_buffer("action_std", torch.ones(cfg.action_dim))

    def set_action_stats(self, actions: torch.Tensor) -> None:
        self.action_mean.copy_(actions.mean(0))
        self.action_std.copy_(actions.std(0).clamp(min=1e-6))

    def normalised(self, slots: torch.Tensor) -> torch.Tensor:
        """(B, N, S, D) slots -> (B, N - 1, A) standardised actions."""
        b, n, s, d = slots.shape
        if (n, d) != (self.cfg.frames, self.cfg.slot_dim):
            raise ValueError(f"the IDM takes {self.cfg.frames} frames of {self.cfg.slot_dim}-d "
                             f"slots, got {n} frames of {d}")
        time = self.time.flip(0)                              # newest frame -> index 0
        tokens = self.slot_in(slots) + time[None, :, None]
        x = torch.cat([self.act.expand(b, -1, -1), tokens.reshape(b, n * s, -1)], 1)
        for block in self.blocks:
            x = block(x)
        return self.head(x[:, : n - 1])

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        """(B, N, S, D) -> actions (B, N - 1, A) in the dataset's units."""
        return self.normalised(slots) * self.action_std + self.action_mean

    def standardised(self, actions: torch.Tensor) -> torch.Tensor:
        """Actions in the dataset's units -> the standardised units ``normalised`` gives."""
        return (actions - self.action_mean) / self.action_std

    def loss(self, slots: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """MSE in standardised units; ``actions`` (B, N - 1, A)."""
        return F.mse_loss(self.normalised(slots), self.standardised(actions))
