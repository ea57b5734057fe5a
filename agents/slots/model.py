"""The stage-1 object-centric video model: frames -> slots -> features, masks and pixels.

Encoder (a CNN trained from scratch with a soft position embedding, or frozen DINOv2 patch
features) -> feature projection -> Slot Attention (learned-Gaussian slots on the first frame,
3 iterations; a post-norm Transformer transition from the previous frame's slots after it,
1 iteration) -> two-stage decoder: an MLP broadcast decoder from every slot to a feature map and
an alpha logit per encoder location (masks = softmax over slots, features summed), then a CNN
image decoder from the summed feature map to pixels. Loss: image MSE (+ feature MSE to frozen
encoder features) (+ the mask-supervision term of ``mask_loss``), averaged over the clip.

With ``reference_frames`` (Invariant Slot Attention, Biza et al., ICML 2023, translation and
scale) every slot is ``[appearance, position (y, x), scale (y, x)]``: its frame, the
attention-weighted mean and standard deviation of the encoder grid in grid units ([-1, 1] across
the grid), recomputed in every iteration and carried from frame to frame (the transition
predicts the appearance only). Keys, values and the broadcast decoder see every location in each
slot's frame, ``(g - p) / s``, and the CNN encoder has no absolute position embedding, so the
appearance of an object that moves is the same vector.

``encode`` runs a clip; ``encode_step`` runs one frame from the previous frame's slots, for
closed-loop control, and gives the same slots as ``encode`` for the same initial noise.
Frames enter as uint8 (..., 3, H, W) camera frames of any size; ``preprocess`` crops and resizes.
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from agents.slots.config import SlotConfig
from agents.slots.mask_loss import mask_supervision_loss


# -- input ------------------------------------------------------------------------------------
def crop_box(cfg: SlotConfig, height: int, width: int) -> tuple[int, int, int, int]:
    t, b, l, r = cfg.crop
    return (round(t * height), round(b * height), round(l * width), round(r * width))


def preprocess(cfg: SlotConfig, frames: torch.Tensor) -> torch.Tensor:
    """uint8 or [0, 1] float (N, 3, H, W) camera frames -> float (N, 3, h, w) in [0, 1]."""
    if frames.dtype == torch.uint8:
        frames = frames.float() / 255.0
    y0, y1, x0, x1 = crop_box(cfg, *frames.shape[-2:])
    x = frames[..., y0:y1, x0:x1]
    if tuple(x.shape[-2:]) != tuple(cfg.image_size):
        x = F.interpolate(x, size=cfg.image_size, mode="bilinear", antialias=True,
                          align_corners=False).clamp(0, 1)
    return x


def preprocess_labels(cfg: SlotConfig, labels: torch.Tensor) -> torch.Tensor:
    """uint8 (N, H, W) object labels -> (N, h, w), the same crop, nearest neighbour."""
    y0, y1, x0, x1 = crop_box(cfg, *labels.shape[-2:])
    x = labels[..., y0:y1, x0:x1]
    if tuple(x.shape[-2:]) != tuple(cfg.image_size):
        x = F.interpolate(x[:, None].float(), size=cfg.image_size, mode="nearest")[:, 0]
    return x.to(torch.uint8)


# -- grids and slot-centric reference frames --------------------------------------------------
def grid_coords(h: int, w: int) -> torch.Tensor:
    """(h*w, 4) soft-position inputs [y, x, 1 - y, 1 - x] on cell centres."""
    ys = (torch.arange(h) + 0.5) / h
    xs = (torch.arange(w) + 0.5) / w
    yy, xx = torch.meshgrid(ys, xs, indexing="ij")
    g = torch.stack([yy, xx], -1).reshape(-1, 2)
    return torch.cat([g, 1 - g], -1)


FRAME_DIMS = 4          # a slot's last values with reference frames: position (y, x), scale (y, x)
INIT_SCALE = 0.1        # a first frame's slots start at the grid's centre with this scale
MIN_SCALE, MAX_SCALE = 0.02, 2.0   # grid units; a cell of the cpu grid is 0.05-0.0625 wide


def frame_grid(h: int, w: int) -> torch.Tensor:
    """(h*w, 2) cell centres [y, x] in grid units: -1 to 1 across the encoder grid."""
    return grid_coords(h, w)[:, :2] * 2 - 1


def relative_grid(grid: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
    """(L, 2) grid and (..., S, 4) frames [position, scale] -> (..., S, L, 2): every location
    in each slot's frame, ``(g - p) / s``."""
    return (grid - frames[..., None, :2]) / frames[..., None, 2:]


def attention_frames(weights: torch.Tensor, grid: torch.Tensor, eps: float = 1e-8
                     ) -> torch.Tensor:
    """(N, S, L) attention normalised over locations -> (N, S, 4) frames: the weighted mean of
    the (L, 2) grid and its weighted standard deviation per axis in [MIN_SCALE, MAX_SCALE]."""
    pos = weights @ grid
    var = torch.einsum("nsl,nsld->nsd", weights, (grid - pos[..., None, :]) ** 2)
    return torch.cat([pos, (var + eps).sqrt().clamp(MIN_SCALE, MAX_SCALE)], -1)


def split_frames(slots: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(..., D) slots with reference frames -> appearance (..., D - 4), frames (..., 4)."""
    return slots[..., :-FRAME_DIMS], slots[..., -FRAME_DIMS:]


# -- encoders ---------------------------------------------------------------------------------
class CNNEncoder(nn.Module):
    """Conv 5x5 stack (ReLU) + soft position embedding (none with ``reference_frames``: the
    features stay translation-equivariant); trained with the model."""

    def __init__(self, cfg: SlotConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 3
        for c, s in zip(cfg.cnn_channels, cfg.cnn_strides):
            layers += [nn.Conv2d(c_in, c, 5, stride=s, padding=2), nn.ReLU()]
            c_in = c
        layers.append(nn.Conv2d(c_in, cfg.feature_dim, 1))
        self.net = nn.Sequential(*layers)
        stride = math.prod(cfg.cnn_strides)
        self.grid = (cfg.image_size[0] // stride, cfg.image_size[1] // stride)
        self.register_buffer("coords", grid_coords(*self.grid), persistent=False)
        self.pos = None if cfg.reference_frames else nn.Linear(4, cfg.feature_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.net((x - 0.5) / 0.5)                                   # (N, C, h, w)
        if tuple(f.shape[-2:]) != self.grid:
            raise ValueError(f"encoder grid {tuple(f.shape[-2:])} != expected {self.grid}")
        if self.pos is None:
            return f.flatten(2).transpose(1, 2)
        return f.flatten(2).transpose(1, 2) + self.pos(self.coords)     # (N, h*w, C)


class DINOv2Encoder(nn.Module):
    """Frozen DINOv2 patch features: the last block's output without the final LayerNorm,
    CLS (and register) tokens dropped. ImageNet normalisation (the released code divides by the
    mean; that quirk is not reproduced)."""

    MEAN = (0.485, 0.456, 0.406)
    STD = (0.229, 0.224, 0.225)

    def __init__(self, cfg: SlotConfig, backbone: nn.Module | None = None) -> None:
        super().__init__()
        if backbone is None:
            # the optional DINOv2 backbone pulls in transformers (seconds to import)
            from agents.slots.dinov2 import load_dinov2

            backbone = load_dinov2(cfg.dinov2_path)
        self.backbone = backbone.eval().requires_grad_(False)
        bcfg = backbone.config
        if bcfg.hidden_size != cfg.feature_dim:
            raise ValueError(f"DINOv2 hidden size {bcfg.hidden_size} != feature_dim "
                             f"{cfg.feature_dim}")
        p = bcfg.patch_size
        self.grid = (cfg.image_size[0] // p, cfg.image_size[1] // p)
        self.skip = 1 + int(getattr(bcfg, "num_register_tokens", 0) or 0)
        self.register_buffer("mean", torch.tensor(self.MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(self.STD).view(1, 3, 1, 1), persistent=False)

    def train(self, mode: bool = True) -> "DINOv2Encoder":
        super().train(mode)
        self.backbone.eval()            # frozen: no dropout, whatever the model's mode
        return self

    @torch.no_grad()
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.backbone(pixel_values=(x - self.mean) / self.std, output_hidden_states=True)
        return out.hidden_states[-1][:, self.skip:]                   # (N, h*w, 768)


# -- slots ------------------------------------------------------------------------------------
class SlotAttention(nn.Module):
    """Slot Attention (Locatello et al. 2020) as in SlotDiT: softmax over slots + epsilon,
    weighted mean over inputs, GRU and residual MLP; LayerNorm eps 1e-3, q/k/v with bias."""

    def __init__(self, dim: int, mlp_hidden: int, eps: float = 1e-8) -> None:
        super().__init__()
        self.dim, self.eps = dim, eps
        self.norm_in = nn.LayerNorm(dim, eps=1e-3)
        self.norm_slots = nn.LayerNorm(dim, eps=1e-3)
        self.norm_mlp = nn.LayerNorm(dim, eps=1e-3)
        self.q, self.k, self.v = (nn.Linear(dim, dim) for _ in range(3))
        self.gru = nn.GRUCell(dim, dim)
        self.mlp = nn.Sequential(nn.Linear(dim, mlp_hidden), nn.ReLU(), nn.Linear(mlp_hidden, dim))

    def forward(self, x: torch.Tensor, slots: torch.Tensor, iters: int
                ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """x (N, L, D), slots (N, S, D) -> slots and, per iteration, the attention (N, S, L)
        normalised over slots."""
        x = self.norm_in(x)
        k, v = self.k(x), self.v(x)
        attns: list[torch.Tensor] = []
        for _ in range(iters):
            prev = slots
            q = self.q(self.norm_slots(slots))
            logits = torch.einsum("nsd,nld->nsl", q, k) / math.sqrt(self.dim)
            attn = logits.softmax(dim=1)
            attns.append(attn)
            w = attn + self.eps
            w = w / w.sum(dim=-1, keepdim=True)
            updates = torch.einsum("nsl,nld->nsd", w, v)
            slots = self.update(prev, updates)
        return slots, attns

    def update(self, slots: torch.Tensor, updates: torch.Tensor) -> torch.Tensor:
        """The recurrent step: GRU from (N, S, D) slots with the updates, residual MLP."""
        n, s, d = slots.shape
        slots = self.gru(updates.reshape(n * s, d), slots.reshape(n * s, d)).reshape(n, s, d)
        return slots + self.mlp(self.norm_mlp(slots))


class InvariantSlotAttention(SlotAttention):
    """Slot Attention with slot-centric reference frames (Invariant Slot Attention, translation
    and scale): slots (N, S, D + 4) are [appearance, position, scale]. Each iteration's keys and
    values are ``f(K(x) + g(rel))`` and ``f(V(x) + g(rel))``, with ``rel`` the grid in each
    slot's frame, ``g`` linear and ``f`` a pre-norm MLP shared by both; the frames are then
    recomputed from the attention. A last attention round after the updates gives the final
    slots' frames, so there are ``iters + 1`` attention maps. ``dim`` is the appearance's."""

    def __init__(self, dim: int, mlp_hidden: int, grid: tuple[int, int], eps: float = 1e-8
                 ) -> None:
        super().__init__(dim, mlp_hidden, eps)
        self.register_buffer("grid", frame_grid(*grid), persistent=False)
        self.grid_proj = nn.Linear(2, dim)
        self.grid_mlp = nn.Sequential(nn.LayerNorm(dim, eps=1e-3), nn.Linear(dim, dim),
                                      nn.ReLU(), nn.Linear(dim, dim))

    def forward(self, x: torch.Tensor, slots: torch.Tensor, iters: int
                ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """x (N, L, D), slots (N, S, D + 4) -> slots and, per attention round, the attention
        (N, S, L) normalised over slots."""
        x = self.norm_in(x)
        k_in, v_in = self.k(x)[:, None], self.v(x)[:, None]            # (N, 1, L, D)
        appearance, frames = split_frames(slots)
        attns: list[torch.Tensor] = []
        for i in range(iters + 1):
            rel = self.grid_proj(relative_grid(self.grid, frames))      # (N, S, L, D)
            q = self.q(self.norm_slots(appearance))
            logits = torch.einsum("nsd,nsld->nsl", q, self.grid_mlp(k_in + rel))
            attn = (logits / math.sqrt(self.dim)).softmax(dim=1)
            attns.append(attn)
            w = attn + self.eps
            w = w / w.sum(dim=-1, keepdim=True)
            frames = attention_frames(w, self.grid)
            if i == iters:
                break
            updates = torch.einsum("nsl,nsld->nsd", w, self.grid_mlp(v_in + rel))
            appearance = self.update(appearance, updates)
        return torch.cat([appearance, frames], -1), attns


class LearnedRandomInit(nn.Module):
    """First-frame slots ``mu + sigma * noise``; mu and sigma are learned, sigma is used directly
    (SlotDiT's ``LearnedRandom``). ``mu`` is shared by all slots, or with ``per_slot`` one per
    slot (learned queries, N(0, 0.25) init, sigma starting at 0.1 of SlotDiT's range). With
    ``frames`` each slot gets the frame [0, 0, INIT_SCALE, INIT_SCALE] appended (the grid's
    centre, as the paper's zero position init)."""

    def __init__(self, num_slots: int, dim: int, per_slot: bool = False,
                 frames: bool = False) -> None:
        super().__init__()
        self.num_slots, self.frames = num_slots, frames
        bound = math.sqrt(6.0 / (1 + dim))
        if per_slot:
            self.mu = nn.Parameter(0.5 * torch.randn(1, num_slots, dim))
            self.sigma = nn.Parameter(torch.empty(1, 1, dim).uniform_(-0.1 * bound, 0.1 * bound))
        else:
            self.mu = nn.Parameter(torch.empty(1, 1, dim).uniform_(-bound, bound))
            self.sigma = nn.Parameter(torch.empty(1, 1, dim).uniform_(-bound, bound))

    def forward(self, batch: int, generator: torch.Generator | None = None) -> torch.Tensor:
        # drawn on the CPU (the generator's device), so any device draws the same slots
        noise = torch.randn(batch, self.num_slots, self.mu.shape[-1],
                            generator=generator).to(self.mu)
        slots = self.mu + self.sigma * noise
        if not self.frames:
            return slots
        start = slots.new_tensor([0.0, 0.0, INIT_SCALE, INIT_SCALE])
        return torch.cat([slots, start.expand(*slots.shape[:-1], FRAME_DIMS)], -1)


class Transition(nn.Module):
    """Post-norm Transformer block over a frame's slots (no positional encoding, bias-free
    attention): ``y = LN(s + MHSA(s))``, ``s' = LN(y + MLP(y))``. With ``frames`` it predicts
    the appearance alone and the slots keep their frames, which the next frame's Slot
    Attention starts from (and recomputes)."""

    def __init__(self, dim: int, heads: int, mlp: int, frames: bool = False) -> None:
        super().__init__()
        self.frames = frames
        self.attn = nn.MultiheadAttention(dim, heads, bias=False, batch_first=True)
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(dim, mlp), nn.ReLU(), nn.Linear(mlp, dim))

    def forward(self, slots: torch.Tensor) -> torch.Tensor:
        if self.frames:
            appearance, frames = split_frames(slots)
            return torch.cat([self.block(appearance), frames], -1)
        return self.block(slots)

    def block(self, slots: torch.Tensor) -> torch.Tensor:
        y = self.norm1(slots + self.attn(slots, slots, slots, need_weights=False)[0])
        return self.norm2(y + self.mlp(y))


# -- decoders ---------------------------------------------------------------------------------
class BroadcastDecoder(nn.Module):
    """Stage A: every slot broadcast to every encoder location (+ a learned position table, or
    a linear embedding of the location's coordinates),
    an MLP to ``feature_dim`` features and one alpha logit. Without the initial LayerNorm the
    first layer is applied to slot and position separately and summed (the same function).
    With ``reference_frames`` the slot's appearance is broadcast and the position is a linear
    embedding of the grid in the slot's own frame, ``(g - p) / s``."""

    def __init__(self, cfg: SlotConfig, grid: tuple[int, int]) -> None:
        super().__init__()
        self.frames = cfg.reference_frames
        d, h = cfg.slot_dim - FRAME_DIMS * self.frames, cfg.decoder_hidden
        self.pos_kind = cfg.decoder_pos
        if self.frames:    # a relative decoder whose centre and scale are the slot's frame
            self.register_buffer("coords", frame_grid(*grid), persistent=False)
            self.pos_proj = nn.Linear(2, d)
        elif cfg.decoder_pos == "learned":
            self.pos = nn.Parameter(torch.randn(1, 1, grid[0] * grid[1], d) / math.sqrt(d))
        elif cfg.decoder_pos == "coords":  # a soft position embedding, smooth in space
            self.register_buffer("coords", grid_coords(*grid), persistent=False)
            self.pos_proj = nn.Linear(4, d)
        else:              # "relative": offsets from a centre read out of each slot
            self.register_buffer("coords", grid_coords(*grid)[:, :2], persistent=False)
            self.centre = nn.Linear(d, 2)
            self.pos_proj = nn.Linear(4, d)
        self.norm = nn.LayerNorm(d) if cfg.decoder_initial_norm else None
        self.first = nn.Linear(d, h)
        rest: list[nn.Module] = [nn.ReLU()]
        for _ in range(cfg.decoder_layers - 2):
            rest += [nn.Linear(h, h), nn.ReLU()]
        rest.append(nn.Linear(h, cfg.feature_dim + 1))
        self.rest = nn.Sequential(*rest)

    def centres(self, slots: torch.Tensor) -> torch.Tensor:
        """(..., S, D) slots -> (..., S, 2) centres (y, x as fractions of the image): read out
        of each slot, or with reference frames the slot's position."""
        if self.frames:
            return (split_frames(slots)[1][..., :2] + 1) / 2
        return torch.sigmoid(self.centre(slots))

    def position(self, slots: torch.Tensor) -> torch.Tensor:
        """The position embedding added to each broadcast slot: (1, 1, L, D) for a table or
        coordinates; (N, S, L, D) for ``relative``, an embedding of [dy, dx, dy^2, dx^2] from
        each slot's centre to every location, so a mask is a function of the offset; (N, S, L, D)
        with reference frames, an embedding of the grid in each slot's frame."""
        if self.frames:
            return self.pos_proj(relative_grid(self.coords, split_frames(slots)[1]))
        if self.pos_kind == "learned":
            return self.pos
        if self.pos_kind == "coords":
            return self.pos_proj(self.coords)[None, None]
        off = self.coords[None, None] - self.centres(slots)[:, :, None]   # (N, S, L, 2)
        return self.pos_proj(torch.cat([off, off * off], -1) * 4.0)

    def forward(self, slots: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """slots (N, S, D) -> features (N, L, C) summed over slots, masks (N, S, L)."""
        pos = self.position(slots)
        if self.frames:
            slots = split_frames(slots)[0]
        if self.norm is not None:
            h = self.first(self.norm(slots[:, :, None] + pos))
        else:
            h = self.first(slots)[:, :, None] + F.linear(pos, self.first.weight)
        out = self.rest(h)                                              # (N, S, L, C + 1)
        feats, alpha = out[..., :-1], out[..., -1]
        masks = alpha.softmax(dim=1)
        return torch.einsum("nsl,nslc->nlc", masks, feats), masks


class ResBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.norm1 = nn.GroupNorm(min(32, c_in), c_in, eps=1e-6)
        self.conv1 = nn.Conv2d(c_in, c_out, 3, padding=1)
        self.norm2 = nn.GroupNorm(min(32, c_out), c_out, eps=1e-6)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1)
        self.skip = nn.Conv2d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv1(F.silu(self.norm1(x)))
        h = self.conv2(F.silu(self.norm2(h)))
        return self.skip(x) + h


class AttnBlock(nn.Module):
    def __init__(self, c: int) -> None:
        super().__init__()
        self.norm = nn.GroupNorm(min(32, c), c, eps=1e-6)
        self.qkv = nn.Conv2d(c, 3 * c, 1)
        self.proj = nn.Conv2d(c, c, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, c, h, w = x.shape
        q, k, v = self.qkv(self.norm(x)).flatten(2).transpose(1, 2).chunk(3, dim=-1)
        out = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(n, c, h, w)
        return x + self.proj(out)


class ImageDecoder(nn.Module):
    """Stage B, a VQGAN/LDM-style CNN decoder (no time embedding): conv_in, a middle block,
    levels from coarse to fine with ResBlocks and nearest x2 upsampling, GroupNorm, SiLU,
    conv_out to RGB; bilinearly resized to the image size when the grid does not divide it."""

    def __init__(self, cfg: SlotConfig, grid: tuple[int, int]) -> None:
        super().__init__()
        ch, mult = cfg.image_decoder_channels, cfg.image_decoder_mult
        self.out_size = tuple(cfg.image_size)
        c = ch * mult[-1]
        self.conv_in = nn.Conv2d(cfg.feature_dim, c, 3, padding=1)
        mid: list[nn.Module] = [ResBlock(c, c)]
        if cfg.image_decoder_attention:
            mid += [AttnBlock(c), ResBlock(c, c)]
        self.mid = nn.Sequential(*mid)
        levels: list[nn.Module] = []
        for i, m in enumerate(reversed(mult)):
            blocks: list[nn.Module] = []
            for _ in range(cfg.image_decoder_res_blocks):
                blocks.append(ResBlock(c, ch * m))
                c = ch * m
            if cfg.image_decoder_attention and i == 0:
                blocks.append(AttnBlock(c))
            if i < len(mult) - 1:
                blocks += [nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv2d(c, c, 3, padding=1)]
            levels.append(nn.Sequential(*blocks))
        self.levels = nn.Sequential(*levels)
        self.norm_out = nn.GroupNorm(min(32, c), c, eps=1e-6)
        self.conv_out = nn.Conv2d(c, 3, 3, padding=1)
        self.grid = grid

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        """features (N, L, C) -> images (N, 3, H, W), unclamped."""
        n, _, c = feats.shape
        x = feats.transpose(1, 2).reshape(n, c, *self.grid)
        x = self.levels(self.mid(self.conv_in(x)))
        x = self.conv_out(F.silu(self.norm_out(x)))
        if tuple(x.shape[-2:]) != self.out_size:
            x = F.interpolate(x, size=self.out_size, mode="bilinear", align_corners=False)
        return x


# -- the model --------------------------------------------------------------------------------
class SlotModel(nn.Module):
    def __init__(self, cfg: SlotConfig, dinov2: nn.Module | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = CNNEncoder(cfg) if cfg.encoder == "cnn" else DINOv2Encoder(cfg, dinov2)
        self.grid = self.encoder.grid
        frames = cfg.reference_frames
        c, d = cfg.feature_dim, cfg.slot_dim - FRAME_DIMS * frames     # d: Slot Attention's width
        self.project = nn.Sequential(nn.LayerNorm(c), nn.Linear(c, c), nn.ReLU(), nn.Linear(c, d))
        self.init = LearnedRandomInit(cfg.num_slots, d, cfg.slot_init == "per-slot", frames)
        self.slot_attention = (InvariantSlotAttention(d, cfg.slot_mlp_hidden, self.grid)
                               if frames else SlotAttention(d, cfg.slot_mlp_hidden))
        self.transition = Transition(d, cfg.transition_heads, cfg.transition_mlp, frames)
        self.decoder = BroadcastDecoder(cfg, self.grid)
        self.image_decoder = ImageDecoder(cfg, self.grid)
        self._init_weights()

    def _init_weights(self) -> None:
        """Xavier-uniform weights and zero biases (except the frozen backbone and the slot
        init / position tables), orthogonal GRU recurrent weights, zero GRU biases."""
        for name, p in self.named_parameters():
            if name.startswith(("encoder.backbone", "init.", "decoder.pos")):
                continue
            if name.endswith("bias"):
                nn.init.zeros_(p)
            elif p.ndim > 1:
                nn.init.xavier_uniform_(p)
        gru = self.slot_attention.gru
        nn.init.orthogonal_(gru.weight_hh)
        nn.init.zeros_(gru.bias_ih)
        nn.init.zeros_(gru.bias_hh)

    # -- encoding ------------------------------------------------------------------------------
    def prepare(self, frames: torch.Tensor, preprocessed: bool = False) -> torch.Tensor:
        """(N, 3, H, W) camera frames (or, with ``preprocessed``, frames already cropped and
        resized to the input size) -> float input in [0, 1]."""
        if not preprocessed:
            return preprocess(self.cfg, frames)
        if tuple(frames.shape[-2:]) != tuple(self.cfg.image_size):
            raise ValueError(f"preprocessed frames are {tuple(frames.shape[-2:])}, the model "
                             f"takes {tuple(self.cfg.image_size)}")
        return frames.float() / 255.0 if frames.dtype == torch.uint8 else frames

    def features(self, frames: torch.Tensor, preprocessed: bool = False) -> torch.Tensor:
        """(N, 3, H, W) frames -> encoder features (N, L, C)."""
        return self.encoder(self.prepare(frames, preprocessed))

    def encode_step(self, frame: torch.Tensor | None, prev: torch.Tensor | None = None,
                    generator: torch.Generator | None = None, features: torch.Tensor | None = None,
                    preprocessed: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """One frame (B, 3, H, W) and the previous frame's slots (B, S, D) or None ->
        slots (B, S, D), attention (B, S, L)."""
        feats = self.features(frame, preprocessed) if features is None else features
        slots, attns = self._slot_step(feats, prev, generator)
        return slots, attns[-1]

    def _slot_step(self, feats: torch.Tensor, prev: torch.Tensor | None,
                   generator: torch.Generator | None) -> tuple[torch.Tensor, list[torch.Tensor]]:
        x = self.project(feats)
        if prev is None:
            init, iters = self.init(x.shape[0], generator), self.cfg.iters_first
        else:
            init, iters = self.transition(prev), self.cfg.iters
        return self.slot_attention(x, init, iters)

    def encode(self, frames: torch.Tensor, generator: torch.Generator | None = None,
               return_all: bool = False, preprocessed: bool = False) -> Any:
        """Clip (B, T, 3, H, W) -> slots (B, T, S, D) (with ``return_all``: also Slot
        Attention's weights, a list over iterations of (B, T, S, L), and encoder features
        (B, T, L, C))."""
        b, t = frames.shape[:2]
        feats = self.features(frames.flatten(0, 1), preprocessed).unflatten(0, (b, t))
        slots, attns, prev = [], [], None
        for i in range(t):
            prev, per_iter = self._slot_step(feats[:, i], prev, generator)
            slots.append(prev)
            attns.append(per_iter)
        out = torch.stack(slots, 1)
        if not return_all:
            return out
        # per iteration k: (B, T, S, L), frames with fewer iterations repeat their last one
        n = max(len(a) for a in attns)
        per_iter = [torch.stack([a[min(k, len(a) - 1)] for a in attns], 1) for k in range(n)]
        return out, per_iter, feats

    # -- decoding ------------------------------------------------------------------------------
    def decode(self, slots: torch.Tensor, return_features: bool = False) -> Any:
        """Slots (B, T, S, D) -> frames (B, T, 3, H, W) in [0, 1] and masks (B, T, S, h, w)
        on the encoder grid (with ``return_features`` also the features (B, T, L, C))."""
        b, t = slots.shape[:2]
        feats, masks = self.decoder(slots.flatten(0, 1))
        images = self.image_decoder(feats)
        frames = images.unflatten(0, (b, t))
        masks = masks.unflatten(0, (b, t)).unflatten(-1, self.grid)
        if return_features:
            return frames, masks, feats.unflatten(0, (b, t))
        return frames.clamp(0, 1), masks

    def masks_at_image_size(self, masks: torch.Tensor) -> torch.Tensor:
        """(B, T, S, h, w) grid masks -> (B, T, S, H, W), bilinear (still summing to 1)."""
        b, t = masks.shape[:2]
        up = F.interpolate(masks.flatten(0, 1), size=self.cfg.image_size, mode="bilinear",
                           align_corners=False)
        return up.unflatten(0, (b, t))

    # -- training ------------------------------------------------------------------------------
    def forward(self, frames: torch.Tensor, labels: torch.Tensor | None = None,
                generator: torch.Generator | None = None, preprocessed: bool = False,
                order: str = "matched") -> dict[str, torch.Tensor]:
        """Loss on a clip of uint8 frames (B, T, 3, H, W); ``labels`` (B, T, H, W) ground-truth
        object labels are used only with ``mask_supervision`` (never by ``encode``). With
        ``preprocessed`` both are already at the model's input size."""
        cfg = self.cfg
        b, t = frames.shape[:2]
        target = self.prepare(frames.flatten(0, 1), preprocessed).unflatten(0, (b, t))
        slots, attn, feats = self.encode(target, generator, return_all=True, preprocessed=True)
        recon, masks, feats_hat = self.decode(slots, return_features=True)
        out: dict[str, torch.Tensor] = {}
        out["image_loss"] = F.mse_loss(recon.clamp(0, 1), target)
        loss = cfg.image_loss_weight * out["image_loss"]
        if cfg.feature_loss_weight > 0:
            out["feature_loss"] = F.mse_loss(feats_hat, feats.detach())
            loss = loss + cfg.feature_loss_weight * out["feature_loss"]
        if cfg.mask_supervision:
            if labels is None:
                raise ValueError("mask_supervision is on: pass the clip's ground-truth labels")
            lab = labels if preprocessed else \
                preprocess_labels(cfg, labels.flatten(0, 1)).unflatten(0, (b, t))
            out["mask_loss"] = mask_supervision_loss(
                masks.flatten(-2), lab, self.grid,
                attn if cfg.mask_supervise_attention else None, cfg.num_slots, order,
                self.decoder.centres(slots) if cfg.decoder_pos == "relative" else None,
                cfg.centre_loss_weight)
            loss = loss + cfg.mask_loss_weight * out["mask_loss"]
        out["loss"] = loss
        out.update(slots=slots, recon=recon.clamp(0, 1), masks=masks, target=target)
        return out
