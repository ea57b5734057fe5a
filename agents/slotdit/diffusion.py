"""Diffusion Forcing over slot windows: per-frame noise levels, v-prediction, fused min-SNR
weighting, DDIM sampling with clean context frames, joint text + history guidance, and
SlotDiT's autoregressive rollout.

Conventions (``../shared/reference/slotdit.md`` sections 4 and 12): K = 1000 discrete levels
k = 0..K-1 with SlotDiT's cosine schedule (s = 1e-4, no beta clipping); k = -1 means "clean, do
not update" and enters the network with the k = 0 embedding. Tensors are (B, T, S, D): batch,
frames of the window, slots, slot dimension; levels are (B, T), one per frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

# model(x (B, T, S, D), k (B, T) >= 0, text (B, L, E), text_mask (B, L), null (B,) bool) -> v
ModelFn = Callable[..., torch.Tensor]


@dataclass(frozen=True)
class DiffusionConfig:
    steps: int = 1000              # K
    schedule_s: float = 1e-4       # cosine offset (SlotDiT; DFoT uses 0.008)
    snr_clip: float = 5.0          # c
    cum_snr_decay: float = 0.9     # delta
    sampling_steps: int = 50       # DDIM steps N_s
    eta: float = 0.0
    guidance_scale: float = 1.5
    # What the unconditional branch drops: "history+text" (SlotDiT: the null caption and the
    # history re-noised to K - 1) or "text" (the null caption only; the history stays clean).
    guidance: str = "history+text"
    # Sampling order: "full" denoises every new frame together (SlotDiT); "pyramid" (Diffusion
    # Forcing's) keeps each new frame one DDIM step behind the one before it, so a frame is
    # denoised against nearly clean predecessors (sampling_steps + new frames - 1 model calls).
    schedule: str = "full"
    window: int = 10               # frames per window
    history: int = 4               # frames kept as history after the first window
    # Training: with this probability a sample's first 1 or ``history`` frames are clean (k = 0),
    # the configuration sampling uses. 0 is SlotDiT / DFoT (all levels independent); a short
    # CPU run learns to use its history much sooner with 0.5.
    context_prob: float = 0.0
    # Training: with this probability every frame of a sample shares one level (drawn once),
    # the configuration "full" sampling denoises; clean history frames (``context_prob``) stay
    # clean. 0 is SlotDiT / DFoT: with independent levels, the case every step of sampling
    # meets (no future frame cleaner than the others) is a vanishing share of training.
    shared_level_prob: float = 0.0

    def __post_init__(self) -> None:
        if not 0 < self.sampling_steps <= self.steps:
            raise ValueError(f"sampling_steps must be in 1..{self.steps}, got "
                             f"{self.sampling_steps}")
        if not 0 < self.history < self.window:
            raise ValueError(f"history must be in 1..window-1, got {self.history}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {', '.join(SCHEDULES)}, got "
                             f"{self.schedule!r}")
        if self.guidance not in GUIDANCE:
            raise ValueError(f"guidance must be one of {', '.join(GUIDANCE)}, got "
                             f"{self.guidance!r}")
        if not 0.0 <= self.context_prob <= 1.0:
            raise ValueError(f"context_prob must be in [0, 1], got {self.context_prob}")
        if not 0.0 <= self.shared_level_prob <= 1.0:
            raise ValueError(f"shared_level_prob must be in [0, 1], got "
                             f"{self.shared_level_prob}")


GUIDANCE = ("history+text", "text")
SCHEDULES = ("full", "pyramid")


def cosine_alphas_cumprod(steps: int, s: float) -> torch.Tensor:
    """alpha-bar_k = f((k + 1) / K) / f(0), f(u) = cos^2((u + s) / (1 + s) * pi / 2) (float64)."""
    u = torch.arange(steps + 1, dtype=torch.float64) / steps
    f = torch.cos((u + s) / (1 + s) * math.pi / 2) ** 2
    return (f[1:] / f[0]).clamp(min=0.0)


def fused_snr_weights(snr: torch.Tensor, clip: float = 5.0, decay: float = 0.9) -> torch.Tensor:
    """Loss weights (B, T) for v-prediction from per-frame SNRs (B, T): fused min-SNR with a
    bidirectional, exclusive EMA of the neighbours' clipped SNR (Diffusion Forcing / DFoT).
    With no neighbour term (``decay * C = 0``) this is ``min(SNR, c) / (SNR + 1)``."""
    r = snr.clamp(max=clip) / clip
    rho = snr / clip

    def exclusive_ema(x: torch.Tensor) -> torch.Tensor:
        out = torch.zeros_like(x)
        acc = x[:, 0]
        for t in range(1, x.shape[1]):
            out[:, t] = acc
            acc = decay * acc + (1 - decay) * x[:, t]
        return out

    cum = 0.5 * (exclusive_ema(r) + exclusive_ema(r.flip(1)).flip(1))
    keep = 1 - decay * cum
    r_f = 1 - keep * (1 - r)
    rho_f = 1 - keep * (1 - rho)
    return clip * r_f / (clip * rho_f + 1)


class Diffusion:
    def __init__(self, cfg: DiffusionConfig = DiffusionConfig()) -> None:
        self.cfg = cfg
        self.alphas_cumprod = cosine_alphas_cumprod(cfg.steps, cfg.schedule_s)
        levels = torch.linspace(-1, cfg.steps - 1, cfg.sampling_steps + 1).long()
        self.ddim_levels = levels               # index m -> level; [-1, 19, ..., 979, 999]

    # -- forward process and parameterisations -------------------------------------------------
    def _ab(self, k: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
        """alpha-bar at levels k (B, T) (k < 0 -> 1), shaped to broadcast against ``like``."""
        ab = torch.where(k < 0, torch.ones((), dtype=torch.float64),
                         self.alphas_cumprod[k.clamp(min=0).cpu()].to(k.device))
        return ab.to(like.dtype).view(*k.shape, *([1] * (like.ndim - k.ndim)))

    def alpha_bar(self, k: torch.Tensor) -> torch.Tensor:
        """alpha-bar at levels k (any shape; k < 0 -> 1), float32."""
        return self._ab(k, torch.zeros((), dtype=torch.float32))

    def snr(self, k: torch.Tensor) -> torch.Tensor:
        ab = self.alphas_cumprod[k.cpu()]
        return (ab / (1 - ab).clamp(min=1e-20)).float()

    def q_sample(self, x0: torch.Tensor, k: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        ab = self._ab(k, x0)
        return ab.sqrt() * x0 + (1 - ab).sqrt() * noise

    def v_target(self, x0: torch.Tensor, k: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        ab = self._ab(k, x0)
        return ab.sqrt() * noise - (1 - ab).sqrt() * x0

    def x0_from_v(self, xk: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        ab = self._ab(k, xk)
        return ab.sqrt() * xk - (1 - ab).sqrt() * v

    def eps_from_v(self, xk: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        ab = self._ab(k, xk)
        return ab.sqrt() * v + (1 - ab).sqrt() * xk

    # -- training --------------------------------------------------------------------------------
    def loss(self, model: ModelFn, x0: torch.Tensor, text: torch.Tensor, text_mask: torch.Tensor,
             null: torch.Tensor | None = None, generator: torch.Generator | None = None,
             ) -> torch.Tensor:
        """Independent uniform levels per (sample, frame), weighted v-MSE over everything
        (with ``shared_level_prob``: some samples' frames share one level; with
        ``context_prob``: some samples start with clean history frames)."""
        return self.loss_terms(model, x0, text, text_mask, null, generator)[0]

    def loss_terms(self, model: ModelFn, x0: torch.Tensor, text: torch.Tensor,
                   text_mask: torch.Tensor, null: torch.Tensor | None = None,
                   generator: torch.Generator | None = None,
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``loss``'s weighted v-MSE, with the network's estimate of the clean frames
        (B, T, S, D) and the levels (B, T) it was made at, for terms on the estimate."""
        b, t = x0.shape[:2]
        k = torch.randint(0, self.cfg.steps, (b, t), generator=generator)
        if self.cfg.shared_level_prob > 0:
            share = torch.rand(b, generator=generator) < self.cfg.shared_level_prob
            k = torch.where(share[:, None], k[:, :1], k)
        k = k.to(x0.device)
        if self.cfg.context_prob > 0:
            pick = torch.rand(b, generator=generator) < self.cfg.context_prob
            n_ctx = torch.where(torch.rand(b, generator=generator) < 0.5, 1, self.cfg.history)
            clean = pick[:, None] & (torch.arange(t)[None] < n_ctx[:, None])
            k = torch.where(clean.to(k.device), 0, k)
        noise = torch.randn(x0.shape, generator=generator).to(x0)
        xk = self.q_sample(x0, k, noise)
        v = model(xk, k, text, text_mask, null)
        w = fused_snr_weights(self.snr(k), self.cfg.snr_clip, self.cfg.cum_snr_decay).to(x0)
        err = (v - self.v_target(x0, k, noise)) ** 2
        loss = (w.view(b, t, *([1] * (x0.ndim - 2))) * err).mean()
        return loss, self.x0_from_v(xk, k, v), k

    # -- sampling --------------------------------------------------------------------------------
    def ddim_step(self, x: torch.Tensor, v: torch.Tensor, k: torch.Tensor, k_next: torch.Tensor,
                  generator: torch.Generator | None = None) -> torch.Tensor:
        """One DDIM step per frame from level k to k_next (both (B, T)); frames with
        k == k_next are returned unchanged."""
        ab = self._ab(k.clamp(min=0), x)
        ab_next = self._ab(k_next, x)
        x0 = ab.sqrt() * x - (1 - ab).sqrt() * v
        eps = ab.sqrt() * v + (1 - ab).sqrt() * x
        # sigma is 0 for eta = 0 and wherever k_next = -1 (alpha-bar' = 1)
        sigma = self.cfg.eta * ((1 - ab / ab_next) * (1 - ab_next) / (1 - ab).clamp(min=1e-20)
                                ).clamp(min=0).sqrt()
        out = ab_next.sqrt() * x0 + (1 - ab_next - sigma ** 2).clamp(min=0).sqrt() * eps
        if self.cfg.eta > 0:
            out = out + sigma * torch.randn(x.shape, generator=generator).to(x)
        same = (k == k_next).view(*k.shape, *([1] * (x.ndim - k.ndim)))
        return torch.where(same, x, out)

    def schedule_rows(self, context: torch.Tensor) -> torch.Tensor:
        """DDIM indices (R, B, T) into ``ddim_levels`` per sampling iteration and frame, from
        ``sampling_steps`` (pure noise) down to 0 (clean); row r -> r + 1 is one model call.
        "full": every frame at the same index. "pyramid": the j-th new frame (in time order)
        lags j indices behind the first, waiting at pure noise until its turn."""
        m = self.cfg.sampling_steps
        order = torch.cumsum(~context.to(torch.bool), 1) - 1            # (B, T), new frames 0..
        lag = order.clamp(min=0) if self.cfg.schedule == "pyramid" else torch.zeros_like(order)
        r = torch.arange(m + int(lag.max()) + 1).view(-1, 1, 1)
        return (m - r + lag.cpu()[None]).clamp(0, m)

    @torch.no_grad()
    def sample(self, model: ModelFn, x: torch.Tensor, context: torch.Tensor, text: torch.Tensor,
               text_mask: torch.Tensor, guidance_scale: float | None = None,
               generator: torch.Generator | None = None) -> torch.Tensor:
        """Denoise the frames of ``x`` (B, T, S, D) where ``context`` (B, T) is False; context
        frames hold clean values and are kept fixed. Guidance (scale w != 1) runs a conditional
        branch (clean history, the text) and an unconditional one (history re-noised to level
        K - 1 with its embedding, the null caption; with ``guidance="text"`` the clean history
        and the null caption) in one batch and takes ``w * x'_cond - (w - 1) * x'_uncond``
        after each DDIM step."""
        w = self.cfg.guidance_scale if guidance_scale is None else guidance_scale
        b, t = x.shape[:2]
        top = self.cfg.steps - 1
        ctx = context.to(torch.bool).view(b, t, *([1] * (x.ndim - 2)))
        clean = x
        x = torch.where(ctx, clean, torch.randn(x.shape, generator=generator).to(x))
        guided = w != 1.0
        rows = self.schedule_rows(context)
        for i in range(rows.shape[0] - 1):
            k = torch.where(context, -1, self.ddim_levels[rows[i]].to(context.device))
            k_next = torch.where(context, -1, self.ddim_levels[rows[i + 1]].to(context.device))
            if not guided:
                v = model(x, k.clamp(min=0), text, text_mask, None)
                x_new = self.ddim_step(x, v, k, k_next, generator)
            else:
                if self.cfg.guidance == "text":          # the history stays clean
                    x_unc, k_unc, k_unc_next = x, k, k_next
                else:
                    noisy_hist = self.q_sample(clean, torch.full_like(k, top),
                                               torch.randn(x.shape, generator=generator).to(x))
                    x_unc = torch.where(ctx, noisy_hist, x)
                    k_unc = torch.where(context, top, k)
                    k_unc_next = torch.where(context, top, k_next)
                xx = torch.stack([x, x_unc], 1).flatten(0, 1)            # interleaved branches
                kk = torch.stack([k.clamp(min=0), k_unc.clamp(min=0)], 1).flatten(0, 1)
                tt = text.repeat_interleave(2, 0)
                mm = text_mask.repeat_interleave(2, 0)
                null = torch.tensor([False, True], device=x.device).repeat(b)
                v = model(xx, kk, tt, mm, null).unflatten(0, (b, 2))
                x_c = self.ddim_step(x, v[:, 0], k, k_next, generator)
                x_u = self.ddim_step(x_unc, v[:, 1], k_unc, k_unc_next, generator)
                x_new = w * x_c - (w - 1) * x_u
            x = torch.where(ctx, clean, x_new)
        return x

    @torch.no_grad()
    def text_evidence(self, model: ModelFn, x0: torch.Tensor, context: torch.Tensor,
                      text: torch.Tensor, text_mask: torch.Tensor,
                      levels: tuple[int, ...] = (200, 400, 600, 800),
                      generator: torch.Generator | None = None) -> torch.Tensor:
        """How much better the instruction explains the new frames of ``x0`` (B, T, S, D;
        ``context`` (B, T) True for observed frames, kept clean) than the null caption does: at
        each of ``levels`` the new frames are noised (one noise for every sample, so samples
        are compared on the same draw), and the null caption's v-error minus the text's, mean
        over the new frames, is averaged over the levels -> (B,). A diffusion classifier's
        estimate of log p(x | text) - log p(x | null), up to scale; higher: more the text's."""
        b, t = x0.shape[:2]
        new = ~context.to(torch.bool)
        out = torch.zeros(b, device=x0.device)
        null = torch.tensor([False, True], device=x0.device).repeat(b)
        for level in levels:
            k = torch.where(new, level, -1)                                # -1: clean
            noise = torch.randn(x0.shape[1:], generator=generator).to(x0).expand_as(x0)
            xk = torch.where(new.view(b, t, 1, 1), self.q_sample(x0, k, noise), x0)
            target = self.v_target(x0, k, noise)
            xx = xk.repeat_interleave(2, 0)
            kk = k.clamp(min=0).repeat_interleave(2, 0)
            v = model(xx, kk, text.repeat_interleave(2, 0), text_mask.repeat_interleave(2, 0),
                      null).unflatten(0, (b, 2))
            err = ((v - target[:, None]) ** 2).mean((-2, -1))                # (B, 2, T)
            gap = (err[:, 1] - err[:, 0]) * new
            out += gap.sum(1) / new.sum(1).clamp(min=1)
        return out / len(levels)

    @torch.no_grad()
    def rollout(self, model: ModelFn, context: torch.Tensor, horizon: int, text: torch.Tensor,
                text_mask: torch.Tensor, guidance_scale: float | None = None,
                generator: torch.Generator | None = None) -> torch.Tensor:
        """SlotDiT's autoregressive rollout from ``context`` (B, C, S, D) observed frames
        (C < window): the first window holds them and ``window - C`` new frames, every later
        window the last ``history`` frames and ``window - history`` new ones. Returns the
        ``horizon`` generated frames (B, horizon, S, D)."""
        win, hist = self.cfg.window, self.cfg.history
        b, c = context.shape[:2]
        if not 0 < c < win:
            raise ValueError(f"context must have 1..{win - 1} frames, got {c}")
        frames = context
        made = 0
        while made < horizon:
            n_ctx = c if made == 0 else hist
            hist_frames = frames[:, -n_ctx:]
            pad = torch.zeros(b, win - n_ctx, *context.shape[2:], dtype=context.dtype,
                              device=context.device)
            x = torch.cat([hist_frames, pad], 1)
            mask = torch.zeros(b, win, dtype=torch.bool, device=context.device)
            mask[:, :n_ctx] = True
            out = self.sample(model, x, mask, text, text_mask, guidance_scale, generator)
            frames = torch.cat([frames, out[:, n_ctx:]], 1)
            made += win - n_ctx
        return frames[:, c:c + horizon]
