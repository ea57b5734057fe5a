"""The SlotDiT network: a text-conditioned Diffusion Transformer over windows of slot sets.

Tokens are the slots of a window of T frames, laid out frame-major (frame t, slot s); each is
projected to the hidden size. Every frame has its own noise level; its sinusoidal embedding
(an MLP after DDPM's 'flip sin to cos' frequencies) modulates all of that frame's slots. Each
block: adaLN-Zero self-attention over all T*S tokens (RoPE on the frame index only, so the
network is equivariant to permuting the slots of a frame, or on frame and slot index), text
cross-attention with its own (not zeroed) adaLN, adaLN-Zero MLP; a final adaLN + linear back to
the slot dimension. Text tokens go through an MLP; with ``null`` a sample's caption is replaced
by a fixed random null caption (classifier-free guidance). Presets: ``paper`` (hidden 512,
8 blocks, 8 heads, window 10) and ``cpu`` (sized for a 2-core CPU).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from agents.config import ConfigMixin
from agents.slotdit.text import NullCaption


@dataclass(frozen=True)
class DiTConfig(ConfigMixin):
    preset: str = "cpu"
    slot_dim: int = 64
    num_slots: int = 7
    window: int = 10
    hidden: int = 192
    depth: int = 4
    heads: int = 4
    mlp_ratio: float = 4.0
    text_dim: int = 384            # MiniLM's width; T5-small is 512
    text_tokens: int = 20
    rope: str = "temporal"         # "temporal" (slot-equivariant) or "temporal+slot"
    rope_theta: float = 10000.0

    def __post_init__(self) -> None:
        if self.rope not in ("temporal", "temporal+slot"):
            raise ValueError(f"unknown rope {self.rope!r}; valid: temporal, temporal+slot")
        if self.hidden % self.heads or (self.hidden // self.heads) % 4:
            raise ValueError(f"hidden {self.hidden} / heads {self.heads} must give a head "
                             f"dimension divisible by 4 (RoPE rotates pairs)")


PRESETS: dict[str, DiTConfig] = {
    # frame + slot RoPE: with a frame's slots in a consistent order (the slot model's tracking,
    # or state slots), a short run learns which future slot continues which history slot
    "cpu": DiTConfig(rope="temporal+slot"),
    "paper": DiTConfig(preset="paper", slot_dim=128, num_slots=8, window=10, hidden=512,
                       depth=8, heads=8, text_dim=512, text_tokens=20),
}


def preset(name: str, **overrides: Any) -> DiTConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown SlotDiT preset {name!r}; valid: {', '.join(PRESETS)}")
    return PRESETS[name].with_(**overrides)


# -- embeddings -------------------------------------------------------------------------------
def timestep_sinusoid(k: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """DDPM sinusoid, cos half first (flip_sin_to_cos), frequencies exp(-ln(P) i / (dim/2))."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32) / half)
    args = k.float()[..., None] * freqs.to(k.device)
    return torch.cat([torch.cos(args), torch.sin(args)], -1)


class NoiseLevelEmbedding(nn.Module):
    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.freq_dim = max(hidden // 4, 32)
        self.mlp = nn.Sequential(nn.Linear(self.freq_dim, hidden), nn.SiLU(),
                                 nn.Linear(hidden, hidden))

    def forward(self, k: torch.Tensor) -> torch.Tensor:
        return self.mlp(timestep_sinusoid(k, self.freq_dim))


def rope_angles(positions: torch.Tensor, dim: int, theta: float) -> torch.Tensor:
    """(N,) positions -> (N, dim/2) angles t * theta^(-2i/dim)."""
    freqs = theta ** (-torch.arange(0, dim, 2, dtype=torch.float32) / dim)
    return positions.float()[:, None] * freqs[None]


def apply_rope(x: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
    """Rotate interleaved channel pairs (2i, 2i+1) of x (..., N, d) by angles (N, d/2)."""
    x2 = x.float().unflatten(-1, (-1, 2))
    cos, sin = angles.cos(), angles.sin()
    a, b = x2[..., 0], x2[..., 1]
    out = torch.stack([a * cos - b * sin, a * sin + b * cos], -1)
    return out.flatten(-2).to(x.dtype)


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale) + shift


# -- blocks -----------------------------------------------------------------------------------
class SelfAttention(nn.Module):
    def __init__(self, hidden: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(hidden, 3 * hidden)
        self.proj = nn.Linear(hidden, hidden)

    def forward(self, x: torch.Tensor, angles: torch.Tensor) -> torch.Tensor:
        b, n, h = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, h // self.heads).permute(2, 0, 3, 1, 4)
        q, k = apply_rope(q, angles), apply_rope(k, angles)
        out = F.scaled_dot_product_attention(q, k, v)
        return self.proj(out.transpose(1, 2).reshape(b, n, h))


class CrossAttention(nn.Module):
    def __init__(self, hidden: int, heads: int) -> None:
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(hidden, hidden)
        self.kv = nn.Linear(hidden, 2 * hidden)
        self.proj = nn.Linear(hidden, hidden)

    def forward(self, x: torch.Tensor, y: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        b, n, h = x.shape
        d = h // self.heads
        q = self.q(x).view(b, n, self.heads, d).transpose(1, 2)
        k, v = self.kv(y).view(b, y.shape[1], 2, self.heads, d).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask[:, None, None, :])
        return self.proj(out.transpose(1, 2).reshape(b, n, h))


class DiTBlock(nn.Module):
    def __init__(self, hidden: int, heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.attn = SelfAttention(hidden, heads)
        self.norm_q = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        self.norm_kv = nn.LayerNorm(hidden, eps=1e-6)
        self.cross = CrossAttention(hidden, heads)
        self.norm2 = nn.LayerNorm(hidden, elementwise_affine=False, eps=1e-6)
        inner = int(hidden * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(hidden, inner), nn.GELU(approximate="tanh"),
                                 nn.Linear(inner, hidden))
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(hidden, 6 * hidden))      # zeroed
        self.ada_cross = nn.Sequential(nn.SiLU(), nn.Linear(hidden, 3 * hidden))

    def forward(self, x: torch.Tensor, e: torch.Tensor, y: torch.Tensor, y_mask: torch.Tensor,
                angles: torch.Tensor, slots: int) -> torch.Tensor:
        """x (B, T*S, H) tokens, e (B, T, H) frame embeddings: modulation is computed once
        per frame and repeated over the frame's slots."""
        def per_token(m: torch.Tensor) -> torch.Tensor:
            return m.repeat_interleave(slots, dim=1)

        b1, s1, g1, b2, s2, g2 = per_token(self.ada(e)).chunk(6, -1)
        bc, sc, gc = per_token(self.ada_cross(e)).chunk(3, -1)
        x = x + g1 * self.attn(modulate(self.norm1(x), b1, s1), angles)
        x = x + gc * self.cross(modulate(self.norm_q(x), bc, sc), self.norm_kv(y), y_mask)
        return x + g2 * self.mlp(modulate(self.norm2(x), b2, s2))


def deepen_state(state: dict[str, torch.Tensor], depth: int, new_depth: int
                 ) -> dict[str, torch.Tensor]:
    """The weights of a ``depth``-block SlotDiT laid out for ``new_depth`` blocks (a multiple):
    block i becomes block i*r, followed by r-1 copies of it whose adaLN output layers
    (``ada`` and ``ada_cross``) are zeroed, so their gates are 0 and the deeper network computes
    what the shallower one did; training opens the gates, as adaLN-Zero does in a fresh DiT."""
    if depth < 1 or new_depth % depth:
        raise ValueError(f"a SlotDiT of depth {depth} deepens only to a multiple of it, not "
                         f"{new_depth}")
    r = new_depth // depth
    out = {k: v for k, v in state.items() if not k.startswith("blocks.")}
    for key, value in state.items():
        if not key.startswith("blocks."):
            continue
        _, i, rest = key.split(".", 2)
        for c in range(r):
            zero = c > 0 and rest.startswith(("ada.1.", "ada_cross.1."))
            out[f"blocks.{int(i) * r + c}.{rest}"] = torch.zeros_like(value) if zero else value
    return out


class SlotDiT(nn.Module):
    def __init__(self, cfg: DiTConfig) -> None:
        super().__init__()
        self.cfg = cfg
        h = cfg.hidden
        self.embed = nn.Linear(cfg.slot_dim, h)
        self.noise_embed = NoiseLevelEmbedding(h)
        self.caption = nn.Sequential(nn.Linear(cfg.text_dim, h), nn.GELU(approximate="tanh"),
                                     nn.Linear(h, h))
        self.null_caption = NullCaption(cfg.text_tokens, cfg.text_dim)
        self.blocks = nn.ModuleList(DiTBlock(h, cfg.heads, cfg.mlp_ratio)
                                    for _ in range(cfg.depth))
        self.final_norm = nn.LayerNorm(h, elementwise_affine=False, eps=1e-6)
        self.final_ada = nn.Sequential(nn.SiLU(), nn.Linear(h, 2 * h))
        self.final = nn.Linear(h, cfg.slot_dim)
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        for m in self.noise_embed.mlp:
            if isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, std=0.02)
        for block in self.blocks:                     # adaLN-Zero: blocks start as identity
            nn.init.zeros_(block.ada[-1].weight)
            nn.init.zeros_(block.ada[-1].bias)

    def rope(self, t: int, s: int, device: torch.device) -> torch.Tensor:
        d = self.cfg.hidden // self.cfg.heads
        frame = torch.arange(t, device=device).repeat_interleave(s)
        if self.cfg.rope == "temporal":
            return rope_angles(frame, d, self.cfg.rope_theta).to(device)
        slot = torch.arange(s, device=device).repeat(t)
        half = d // 2
        return torch.cat([rope_angles(frame, half, self.cfg.rope_theta),
                          rope_angles(slot, half, self.cfg.rope_theta)], -1).to(device)

    def forward(self, x: torch.Tensor, k: torch.Tensor, text: torch.Tensor,
                text_mask: torch.Tensor, null: torch.Tensor | None = None) -> torch.Tensor:
        """x (B, T, S, D) noisy slots, k (B, T) levels >= 0, text (B, L, E) tokens with
        text_mask (B, L) True for real tokens, null (B,) True where the null caption replaces
        the text -> predicted v (B, T, S, D)."""
        b, t, s, d = x.shape
        if d != self.cfg.slot_dim:
            raise ValueError(f"slots have dimension {d}, the model takes {self.cfg.slot_dim}")
        if null is not None:
            text, text_mask = self.null_caption.drop(text, text_mask, null)
        y = self.caption(text)
        e = self.noise_embed(k)                                        # (B, T, H)
        h = self.embed(x).reshape(b, t * s, -1)
        angles = self.rope(t, s, x.device)
        for block in self.blocks:
            h = block(h, e, y, text_mask, angles, s)
        shift, scale = self.final_ada(e).repeat_interleave(s, dim=1).chunk(2, -1)
        return self.final(modulate(self.final_norm(h), shift, scale)).view(b, t, s, d)
