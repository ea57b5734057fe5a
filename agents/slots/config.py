"""Configuration of the stage-1 slot model, with the ``cpu`` and ``paper`` presets.

``paper`` follows SlotDiT's LanguageTable config (frozen DINOv2 ViT-B/14 at 224x224, 8 slots of
128, feature + image reconstruction, unsupervised). ``cpu`` is the offline default sized for a
2-core machine: a CNN encoder trained from scratch on a crop of the workspace, a two-stage decoder
whose feature map is learned (no feature target that could collapse), and ground-truth mask
supervision during training, because unsupervised slots do not bind in hours on a CPU. Results of
a model trained with ``mask_supervision`` are "mask-supervised slots", never the paper's module.
``cpu-isa`` is ``cpu`` with slot-centric reference frames (``reference_frames``, Invariant Slot
Attention; docs/invariant-slots.md); no checkpoint of it is shipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from agents.config import ConfigMixin


@dataclass(frozen=True)
class SlotConfig(ConfigMixin):
    preset: str = "cpu"
    # -- input: a crop of the camera frame (fractions of height and width), resized ----------
    crop: tuple[float, float, float, float] = (0.0, 1.0, 0.0, 1.0)   # top, bottom, left, right
    image_size: tuple[int, int] = (64, 80)                          # model input (H, W)
    # -- encoder -------------------------------------------------------------------------------
    encoder: str = "cnn"                   # "cnn" (trained from scratch) or "dinov2" (frozen)
    dinov2_path: str | None = None         # local directory for transformers' Dinov2Model
    cnn_channels: tuple[int, ...] = (32, 64, 64)
    cnn_strides: tuple[int, ...] = (2, 1, 1)
    feature_dim: int = 64                  # encoder feature channels = stage-A feature output
    # -- slots ---------------------------------------------------------------------------------
    num_slots: int = 7
    slot_dim: int = 64
    slot_mlp_hidden: int = 256
    slot_init: str = "shared"              # "shared" learned Gaussian (SlotDiT) or "per-slot" means
    iters_first: int = 3
    iters: int = 1
    transition_heads: int = 4
    transition_mlp: int = 256
    # Invariant Slot Attention (Biza et al. 2023): every slot carries a frame, its position and
    # scale (the last 4 of its ``slot_dim`` values); keys, values and the broadcast decoder see
    # the grid relative to that frame, the encoder no absolute position embedding
    reference_frames: bool = False
    # -- decoder: stage A (slot -> features + alpha on the encoder grid) -------------------------
    decoder_hidden: int = 128
    decoder_layers: int = 3
    decoder_initial_norm: bool = False
    decoder_pos: str = "learned"           # "learned" table (DINOSAUR), "coords" or "relative"
    # -- decoder: stage B (features -> pixels) --------------------------------------------------
    image_decoder_channels: int = 32
    image_decoder_mult: tuple[int, ...] = (1, 2)   # one level per entry, upsampling between
    image_decoder_res_blocks: int = 1
    image_decoder_attention: bool = False          # self-attention at the lowest resolution
    # -- losses --------------------------------------------------------------------------------
    image_loss_weight: float = 1.0
    feature_loss_weight: float = 0.0       # MSE to the frozen encoder's features (dinov2 only)
    mask_supervision: bool = False
    mask_loss_weight: float = 1.0
    mask_supervise_attention: bool = True  # also tie Slot Attention's weights (every iteration)
    fixed_order_steps: int = 0             # warm-up steps with ``warmup_order`` for the slots
    warmup_order: str = "label"            # "label" (v -> slot v) or "centre" (nearest centre)
    centre_loss_weight: float = 0.0        # pull a relative decoder's centres to the objects
    # -- training ------------------------------------------------------------------------------
    clip_length: int = 3
    batch_size: int = 4
    lr: float = 1e-3
    warmup_steps: int = 50
    total_steps: int = 3000
    min_lr: float = 1e-6
    grad_clip: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        if self.encoder not in ("cnn", "dinov2"):
            raise ValueError(f"unknown encoder {self.encoder!r}; valid: cnn, dinov2")
        t, b, l, r = self.crop
        if not (0.0 <= t < b <= 1.0 and 0.0 <= l < r <= 1.0):
            raise ValueError(f"crop must be fractions top < bottom, left < right in [0, 1], "
                             f"got {self.crop}")
        if self.encoder == "cnn" and len(self.cnn_channels) != len(self.cnn_strides):
            raise ValueError("cnn_channels and cnn_strides need the same length")
        if self.feature_loss_weight > 0 and self.encoder == "cnn":
            raise ValueError("feature_loss_weight > 0 needs a frozen encoder (dinov2): a target "
                             "from an encoder trained with the model can collapse")
        for name in ("num_slots", "slot_dim", "clip_length", "batch_size", "total_steps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.num_slots < 2:
            raise ValueError("need at least 2 slots")
        if self.decoder_pos not in ("learned", "coords", "relative"):
            raise ValueError(f"unknown decoder_pos {self.decoder_pos!r}; valid: learned, "
                             f"coords, relative")
        if self.reference_frames:
            self._check_reference_frames()
        if self.slot_init not in ("shared", "per-slot"):
            raise ValueError(f"unknown slot_init {self.slot_init!r}; valid: shared, per-slot")
        if self.fixed_order_steps and self.slot_init != "per-slot":
            raise ValueError("a fixed object-to-slot order needs slot_init='per-slot' (shared "
                             "initial slots are exchangeable)")
        if self.warmup_order not in ("label", "centre"):
            raise ValueError(f"unknown warmup_order {self.warmup_order!r}; valid: label, centre")
        if self.warmup_order == "centre" and self.decoder_pos != "relative":
            raise ValueError("warmup_order='centre' needs decoder_pos='relative' (its slots' "
                             "centres are what the objects are matched to)")

    def _check_reference_frames(self) -> None:
        if self.decoder_pos != "relative":
            raise ValueError(f"reference_frames decodes every slot on the grid relative to its "
                             f"own frame: it needs decoder_pos='relative', got "
                             f"{self.decoder_pos!r} (an absolute position table or coordinates "
                             f"would undo the invariance)")
        app = self.slot_dim - 4
        if app < 1 or app % self.transition_heads:
            raise ValueError(f"reference_frames keeps the last 4 of slot_dim for the frame: the "
                             f"appearance, slot_dim - 4 = {app}, must be positive and divisible "
                             f"by transition_heads ({self.transition_heads})")

    @property
    def method(self) -> str:
        """How the slots were trained, in words for manifests and tables."""
        kind = "mask-supervised slots" if self.mask_supervision else "unsupervised slots"
        enc = "frozen DINOv2" if self.encoder == "dinov2" else "CNN encoder from scratch"
        return f"{kind} ({enc})"


# At 224x224 the LanguageTable camera shows blocks in rows 0.13-0.87 over 600 Block-4 episodes;
# this crop keeps them with a margin and drops the far board edge.
LT_CROP = (0.12, 0.92, 0.0, 1.0)

PRESETS: dict[str, SlotConfig] = {
    "cpu": SlotConfig(preset="cpu", crop=LT_CROP, mask_supervision=True, slot_init="per-slot",
                      fixed_order_steps=1000, decoder_pos="relative", centre_loss_weight=10.0),
    # For 224x224 frames of the camera's full 320x180 view (``--framing squash``): objects are
    # 1.78x narrower than in ``crop`` frames, so 112 columns (not 80) keep a block ~6 px wide.
    "cpu-wide": SlotConfig(preset="cpu-wide", crop=LT_CROP, image_size=(64, 112),
                           mask_supervision=True, slot_init="per-slot", fixed_order_steps=1000,
                           decoder_pos="relative", centre_loss_weight=10.0),
    # CLIPort put-block-in-bowl at 224x224: rows from 0.42 hold the board (and a block carried
    # above it); up to 12 objects and the robot need 14 slots. Its labels number the objects in
    # the order they were placed (colours drawn per episode), so the warm-up matches objects
    # to the nearest slot centres instead of label v -> slot v (which bound nothing here).
    "cpu-cliport": SlotConfig(preset="cpu-cliport", crop=(0.42, 1.0, 0.0, 1.0),
                              image_size=(64, 112), num_slots=14, clip_length=2,
                              mask_supervision=True, slot_init="per-slot",
                              fixed_order_steps=1000, warmup_order="centre",
                              decoder_pos="relative", centre_loss_weight=10.0),
    # ``cpu`` with slot-centric reference frames (Invariant Slot Attention): slots are
    # [appearance (60), position (y, x), scale (y, x)], the frame in grid units ([-1, 1])
    "cpu-isa": SlotConfig(preset="cpu-isa", crop=LT_CROP, mask_supervision=True,
                          slot_init="per-slot", fixed_order_steps=1000, decoder_pos="relative",
                          centre_loss_weight=10.0, reference_frames=True),
    "cpu-unsupervised": SlotConfig(preset="cpu-unsupervised", crop=LT_CROP,
                                   mask_supervision=False),
    "paper": SlotConfig(
        preset="paper", crop=(0.0, 1.0, 0.0, 1.0), image_size=(224, 224), encoder="dinov2",
        dinov2_path="weights/dinov2-base", feature_dim=768, num_slots=8, slot_dim=128,
        slot_mlp_hidden=512, transition_heads=4, transition_mlp=512, decoder_hidden=1024,
        decoder_layers=4, decoder_initial_norm=True, image_decoder_channels=64,
        image_decoder_mult=(1, 1, 2, 4, 8), image_decoder_attention=True,
        feature_loss_weight=1.0, mask_supervision=False, clip_length=5, batch_size=8, lr=1e-4,
        warmup_steps=0, total_steps=100_000, min_lr=1e-7,
    ),
    "paper-cliport": SlotConfig(
        preset="paper-cliport", image_size=(336, 336), encoder="dinov2",
        dinov2_path="weights/dinov2-base", feature_dim=768, num_slots=10, slot_dim=128,
        slot_mlp_hidden=512, transition_mlp=512, decoder_hidden=1024, decoder_layers=4,
        decoder_initial_norm=True, image_decoder_channels=64, image_decoder_mult=(1, 2, 4, 8),
        feature_loss_weight=1.0, clip_length=5, batch_size=8, lr=1e-4, warmup_steps=0,
        total_steps=100_000, min_lr=1e-7,
    ),
}


def preset(name: str, **overrides: Any) -> SlotConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown slot preset {name!r}; valid: {', '.join(PRESETS)}")
    return PRESETS[name].with_(**overrides) if overrides else PRESETS[name]

