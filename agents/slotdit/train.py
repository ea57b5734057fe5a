"""Train SlotDiT on cached latents (slots of a frozen slot model, or state slots), resumably.

Windows of ``window`` consecutive frames are drawn from the training episodes; every frame gets
its own noise level (Diffusion Forcing), the caption is replaced by the null caption with
probability ``text_dropout``, and the loss is the fused-min-SNR-weighted v-MSE. An EMA copy of
the weights is kept and used for validation and saved as the model. Validation: autoregressive
rollouts (1 observed frame, then SlotDiT's window/history scheme) from the first frame of
validation episodes, slot MSE over the first 9 / 19 / 29 generated frames (episodes long enough
for each), and, when the stage-1 model is given, PSNR / SSIM of the decoded frames against the
decoded true slots and a picture of predicted vs true frames.

The diffusion runs on the latents mapped by ``agents.slotdit.latent_norm`` (``latent_norm``
in the training config): one scalar to unit variance (``scale``, the default) or PCA
whitening (``whiten``), fitted on the training latents and stored in the checkpoint.

Optional loss terms (``agents.slotdit.auxiliary``) are handed in by the caller: with ``idm``
set in the training config (``--idm``), a frozen IDM reads the DiT's denoised slots and its
actions are held to the dataset's, weight ``idm_weight`` (``agents.idm.consistency``); with
``readout`` set (``--readout``, image slots only), a frozen object-state readout holds the
positions in the denoised slots to those in the true ones, weight ``readout_weight``
(``agents.readout.consistency``). Both are departures from SlotDiT, recorded in the config;
the trainer refuses a config that names a term it was not given.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from agents import checkpoint as ckpt
from agents import device as devices
from agents.config import ConfigMixin
from agents.latents import Latents, latent_files
from agents.slotdit.auxiliary import AuxiliaryLoss, TrainingBatch
from agents.slotdit.diffusion import Diffusion, DiffusionConfig
from agents.slotdit.latent_norm import LatentNorm
from agents.slotdit.model import DiTConfig, SlotDiT, deepen_state
from agents.slotdit.pictures import prediction_strip
from agents.slotdit.predictor import KIND, Predictor, TextCache, save_predictor
from agents.slotdit.text import TextFeatures, make_text_encoder
from agents.slots.metrics import psnr, ssim
from agents.slots.train import load_model
from agents.training_loop import Schedule, run_loop

HORIZONS = (9, 19, 29)
# What a run's plan scorer adds to each validation row (train_slotdit's ``plan_scores``)
PLAN_FIELDS = ("plan_train", "plan_val")
PlanScorer = Callable[[Predictor, Latents, Latents], dict[str, float]]


@dataclass(frozen=True)
class TrainConfig(ConfigMixin):
    steps: int = 4000
    batch_size: int = 32
    lr: float = 2e-4
    warmup_steps: int = 100
    grad_clip: float = 0.05
    ema_decay: float = 0.999
    text_dropout: float = 0.1
    text_encoder: str = "minilm"
    val_episodes: int = 32
    val_sampling_steps: int = 10     # DDIM steps in validation rollouts (sampling uses 50)
    latent_norm: str = "scale"       # "scale" or "whiten" (agents.slotdit.latent_norm)
    latent_gain: float = 1.0         # the map times this (an SNR shift by its square)
    # A frozen IDM checkpoint ("": none) whose actions on the DiT's denoised slots are held to
    # the dataset's, times ``idm_weight`` (agents.idm.consistency; not in SlotDiT)
    idm: str = ""
    idm_weight: float = 0.1
    # A frozen object-state readout ("": none) whose positions in the denoised slots are held
    # to its positions in the true ones (cm^2), times ``readout_weight``
    # (agents.readout.consistency; not in SlotDiT)
    readout: str = ""
    readout_weight: float = 0.001
    seed: int = 0
    # The learning rate after warmup: "constant", or "cosine" down to lr x min_lr_ratio at the
    # run's last step (a schedule over the whole run: its steps cannot change on a resume)
    lr_schedule: str = "constant"
    min_lr_ratio: float = 0.1
    # What a checkpoint keeps to resume from: "full" (float32 weights, EMA and the optimiser's
    # moments, 16 bytes a parameter) or "compact" (float16 weights and EMA, 4 bytes a
    # parameter, small enough to commit: the optimiser's moments restart on a resume, with
    # warmup_steps of re-warmup)
    train_state: str = "full"

    def __post_init__(self) -> None:
        for key in ("idm_weight", "readout_weight"):
            if not getattr(self, key) >= 0:
                raise ValueError(f"{key} must be >= 0, got {getattr(self, key)}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {', '.join(LR_SCHEDULES)}, got "
                             f"{self.lr_schedule!r}")
        if self.train_state not in TRAIN_STATES:
            raise ValueError(f"train_state must be one of {', '.join(TRAIN_STATES)}, got "
                             f"{self.train_state!r}")
        if not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ValueError(f"min_lr_ratio must be in [0, 1], got {self.min_lr_ratio}")


LR_SCHEDULES = ("constant", "cosine")
TRAIN_STATES = ("full", "compact")


def lr_at(t: TrainConfig, step: int, restarted_at: int | None = None) -> float:
    """The learning rate of ``step``: a linear warmup, then constant or cosine over the rest
    of the run's ``steps``; after a resume whose optimiser moments restarted at step
    ``restarted_at``, times a re-warmup over ``warmup_steps``."""
    if step < t.warmup_steps:
        return t.lr * (step + 1) / t.warmup_steps
    lr = t.lr
    if t.lr_schedule == "cosine":
        done = min(1.0, (step - t.warmup_steps) / max(1, t.steps - 1 - t.warmup_steps))
        low = t.lr * t.min_lr_ratio
        lr = low + (t.lr - low) * 0.5 * (1.0 + math.cos(math.pi * done))
    if restarted_at is not None and t.warmup_steps:
        lr *= min(1.0, (step - restarted_at + 1) / t.warmup_steps)
    return lr


def training_windows(lat: Latents, window: int) -> np.ndarray:
    rows = [(e, s) for e in range(lat.num_episodes)
            for s in range(0, lat.length(e) - window + 1)]
    if not rows:
        raise ValueError(f"no episode has {window} frames")
    return np.array(rows)


def matched_mse(pred: torch.Tensor, true: torch.Tensor) -> float:
    """Mean over frames of the MSE between slot sets (T, S, D) under the best slot matching."""
    errs = []
    for p, t in zip(pred, true):
        cost = ((p[:, None] - t[None]) ** 2).mean(-1).numpy()
        r, c = linear_sum_assignment(cost)
        errs.append(float(cost[r, c].mean()))
    return float(np.mean(errs))


@torch.no_grad()
def validate(pred: Predictor, lat: Latents, episodes: list[int], seed: int,
             slot_model=None, frames_out: Path | None = None, title: str = "",
             text_cache: TextCache | None = None) -> dict[str, float]:
    """Rollout slot MSE at each horizon (episodes long enough for it), against repeating the
    context frame, and, with a slot model,
    PSNR / SSIM of decoded predictions against decoded true slots."""
    out: dict[str, float] = {}
    longest = max(lat.length(e) - 1 for e in episodes)
    horizon = min(max(HORIZONS), longest)
    gen = torch.Generator().manual_seed(seed)
    per_h: dict[int, list[float]] = {h: [] for h in HORIZONS}
    psnrs, ssims, all_h, static, matched = [], [], [], [], []
    first_pair = None
    for e in episodes:
        x = lat.slots[lat.episode(e)]
        h_e = min(horizon, len(x) - 1)
        if h_e < 1:
            continue
        y = pred.rollout(x[None, :1], h_e, [lat.instructions[e]], generator=gen,
                         text_cache=text_cache)[0]
        err = ((y - x[1:1 + h_e]) ** 2).mean(dim=(1, 2))
        all_h.append(float(err.mean()))
        matched.append(matched_mse(y, x[1:1 + h_e]))
        static.append(float(((x[:1] - x[1:1 + h_e]) ** 2).mean()))
        for h in HORIZONS:
            if h_e >= h:
                per_h[h].append(float(err[:h].mean()))
        if slot_model is not None:
            fp, _ = slot_model.decode(y[None])
            ft, _ = slot_model.decode(x[None, 1:1 + h_e])
            psnrs.append(psnr(fp[0].numpy(), ft[0].numpy()))
            ssims.append(ssim(fp[0], ft[0]))
            if first_pair is None:
                first_pair = (ft[0], fp[0])
    out["mse"] = float(np.mean(all_h)) if all_h else float("nan")   # up to 29 frames
    # slot sets compared as sets (a slot-equivariant model may permute the slots of a frame)
    out["mse_matched"] = float(np.mean(matched)) if matched else float("nan")
    # the same frames predicted as "nothing moves" (the context frame repeated): a baseline
    out["mse_static"] = float(np.mean(static)) if static else float("nan")
    for h in HORIZONS:
        out[f"mse_{h}"] = float(np.mean(per_h[h])) if per_h[h] else float("nan")
        out[f"n_{h}"] = len(per_h[h])
    if psnrs:
        out["psnr"], out["ssim"] = float(np.mean(psnrs)), float(np.mean(ssims))
    if frames_out is not None and first_pair is not None:
        prediction_strip(first_pair[0], first_pair[1], frames_out, title)
    return out


def check_auxiliary(tcfg: TrainConfig, auxiliary: Sequence[AuxiliaryLoss]) -> None:
    """The terms given must be those the config names (it is the run's record of them)."""
    want = sorted(name for name, on in (("idm_loss", tcfg.idm and tcfg.idm_weight > 0),
                                        ("readout_loss", tcfg.readout and tcfg.readout_weight > 0))
                  if on)
    got = sorted(term.name for term in auxiliary)
    if got != want:
        raise ValueError(f"the training config names the loss terms {want}, the trainer was given "
                         f"{got}; pass auxiliary=IDMConsistency.from_config(tcfg) + "
                         f"ReadoutConsistency.from_config(tcfg)")


def read_latents(files: list[str | Path]) -> Latents:
    """The training latents: one file, or several of one slot model concatenated."""
    parts = [Latents.load(f) for f in files]
    if len({(p.spec.get("representation"), p.spec.get("slot_checkpoint")) for p in parts}) > 1:
        raise ValueError(f"the latents files {[str(f) for f in files]} come from different "
                         f"representations or slot models")
    return parts[0] if len(parts) == 1 else Latents.concat(parts)


def text_encoder(tcfg: TrainConfig, text_features: str | Path | None):
    """The config's frozen text encoder, or its outputs read from ``text_features``."""
    if text_features is None:
        return make_text_encoder(tcfg.text_encoder)
    text = TextFeatures(text_features)
    if text.kind != tcfg.text_encoder:
        raise ValueError(f"the text features {text_features} are of a {text.kind!r} "
                         f"encoder; this run's text_encoder is {tcfg.text_encoder!r}")
    return text


def check_resume(out: Path, cfg: DiTConfig, tcfg: TrainConfig, init_fact: Any) -> None:
    """Refuse to resume a run in ``out`` begun with another config or init."""
    if not (out / ckpt.CONFIG).exists():
        return
    meta = ckpt.read_config(out, KIND)
    # fields added since a run began take their defaults
    theirs = asdict(TrainConfig()) | meta.get("train", {})
    if tcfg.lr_schedule == "constant":         # a constant-rate run may be taken further
        theirs["steps"] = tcfg.steps
    if meta["config"] != asdict(cfg) or theirs != asdict(tcfg):
        differ = sorted(k for k in theirs if theirs[k] != asdict(tcfg).get(k))
        raise ValueError(f"{out} holds a SlotDiT run with another config (training fields "
                         f"that differ: {', '.join(differ) or 'none; the DiT config'}); resume "
                         f"it with its settings or use a new --out")
    if meta.get("init") != init_fact:
        raise ValueError(f"{out} holds a SlotDiT run started from {meta.get('init')}, not "
                         f"from {init_fact}; use a new --out")


def train_and_validation(lat: Latents, val_latents: str | Path | None, tcfg: TrainConfig
                         ) -> tuple[Latents, Latents, int]:
    """(train, validation, validation episodes used): ``val_latents``, or the last 10% of the
    episodes held out."""
    if val_latents is not None:
        val = Latents.load(val_latents)
        if tuple(val.slots.shape[1:]) != tuple(lat.slots.shape[1:]):
            raise ValueError(f"validation latents are {tuple(val.slots.shape[1:])}, training "
                             f"latents {tuple(lat.slots.shape[1:])}")
        return lat, val, min(tcfg.val_episodes, val.num_episodes)
    n_val = min(tcfg.val_episodes, max(1, lat.num_episodes // 10))
    return (lat.split(list(range(lat.num_episodes - n_val))),
            lat.split(list(range(lat.num_episodes - n_val, lat.num_episodes))), n_val)


def latent_map(init_meta: dict[str, Any] | None, tcfg: TrainConfig, slots: torch.Tensor
               ) -> LatentNorm:
    """The init's latent map where it is of the config's kind (and the gain is 1), else one
    fitted on the training slots."""
    if init_meta is not None and tcfg.latent_gain == 1.0:
        theirs = LatentNorm.from_config(init_meta, slots.shape[-1])
        if theirs.kind == tcfg.latent_norm:
            return theirs
    return LatentNorm.fit(slots, tcfg.latent_norm, tcfg.latent_gain)


def networks(cfg: DiTConfig, seed: int, init: str | Path | None, init_depth: int | None,
             dev: torch.device) -> tuple[SlotDiT, SlotDiT]:
    """The trained network and its EMA copy, seeded, started from ``init``'s EMA weights
    where given (laid out deeper where the run is deeper)."""
    torch.manual_seed(seed)
    net = SlotDiT(cfg)
    if init is not None:
        ckpt.load_weights(init, net, adapt=None if init_depth == cfg.depth else
                          lambda st: deepen_state(st, init_depth, cfg.depth))
    net.to(dev)
    return net, copy.deepcopy(net).requires_grad_(False)


def resume(out: Path, net: SlotDiT, ema: SlotDiT, opt: torch.optim.Optimizer
           ) -> tuple[int, float, bool]:
    """Load ``out``'s train state into the networks and optimiser: (step, wall seconds,
    whether the optimiser's moments were kept: not in a compact state)."""
    compact = ckpt.load_compact_train_state(out)
    if compact is not None:
        tensors, meta = compact
        for prefix, model in (("net.", net), ("ema.", ema)):
            model.load_state_dict({k[len(prefix):]: v.float() for k, v in tensors.items()
                                   if k.startswith(prefix)})
        return int(meta["step"]), float(meta["wall_s"]), False
    state = ckpt.load_train_state(out)
    if state is None:
        return 0, 0.0, True
    net.load_state_dict(state["net"])
    ema.load_state_dict(state["ema"])
    opt.load_state_dict(state["optimizer"])
    return int(state["step"]), float(state["wall_s"]), True


def read_init(init: str | Path | None, cfg: DiTConfig, spec: dict[str, Any]
              ) -> tuple[int | None, dict[str, Any] | None, dict[str, Any] | None]:
    """A fine-tune's init: its depth, its config (checked against this run's architecture and
    latents) and what the run records of it; all None without an init."""
    if init is None:
        return None, None, None
    depth = _init_depth(init, cfg)
    meta = ckpt.read_init(init, KIND, asdict(cfg.with_(depth=depth)), spec)
    return depth, meta, ckpt.init_fact(init, meta)


def _init_depth(init: str | Path, cfg: DiTConfig) -> int:
    """The init's depth: this run's, or a divisor of it that the run grows from
    (``deepen_state``); any other difference is left to ``read_init`` to refuse."""
    depth = int(ckpt.read_config(init, KIND)["config"].get("depth", cfg.depth))
    if depth != cfg.depth and (depth < 1 or cfg.depth % depth):
        raise ckpt.CheckpointError(f"--init {init} has {depth} blocks; a run can grow it only "
                                   f"to a multiple of that, not {cfg.depth}")
    return depth


def save_state(out: Path, tcfg: TrainConfig, net: SlotDiT, ema: SlotDiT,
               opt: torch.optim.Optimizer, step: int, wall: float) -> None:
    """The state a run resumes from, as ``tcfg.train_state`` says (``resume`` reads both)."""
    if tcfg.train_state == "compact":
        ckpt.save_compact_train_state(out, {"net": net, "ema": ema}, step, wall)
    else:
        ckpt.save_train_state(out, {"net": net.state_dict(), "ema": ema.state_dict(),
                                    "optimizer": opt.state_dict(), "step": step,
                                    "wall_s": wall})


@dataclass
class Stepper:
    """One optimiser step on a batch of windows drawn for ``step`` (seeded by the step, so a
    resumed run draws what an uninterrupted one would), then the EMA update."""

    net: SlotDiT
    ema: SlotDiT
    opt: torch.optim.Optimizer
    diffusion: Diffusion
    norm: LatentNorm
    cache: TextCache
    train: Latents
    windows: np.ndarray
    offsets: torch.Tensor
    tcfg: TrainConfig
    auxiliary: tuple[AuxiliaryLoss, ...]
    dev: torch.device
    restarted_at: int | None = None      # the step the optimiser's moments restarted at
    lr_of: Callable[[int], float] | None = None   # the rate of a step (default: ``lr_at``)
    bf16: bool = False                   # the forward pass under bfloat16 autocast

    def __call__(self, step: int) -> dict[str, float]:
        tcfg, train, dev = self.tcfg, self.train, self.dev
        rng = np.random.default_rng([tcfg.seed, step])
        pick = self.windows[rng.integers(0, len(self.windows), tcfg.batch_size)]
        starts = train.offsets[torch.as_tensor(pick[:, 0])] + torch.as_tensor(pick[:, 1])
        frames = starts[:, None] + self.offsets                              # (B, T)
        x0 = self.norm.encode(train.slots[frames].to(dev))
        tok, mask = self.cache([train.instructions[e] for e, _ in pick])
        tok, mask = tok.to(dev), mask.to(dev)
        null = torch.from_numpy(rng.random(tcfg.batch_size) < tcfg.text_dropout).to(dev)
        gen = torch.Generator().manual_seed(tcfg.seed * 1_000_003 + step)
        lr = lr_at(tcfg, step, self.restarted_at) if self.lr_of is None else self.lr_of(step)
        for g in self.opt.param_groups:
            g["lr"] = lr
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=self.bf16):
            loss, x0_pred, k = self.diffusion.loss_terms(self.net, x0, tok, mask, null, gen)
        loss, x0_pred = loss.float(), x0_pred.float()
        total, logs = loss, {}
        if self.auxiliary:             # the action between frames a and a + 1 is row a's
            batch = TrainingBatch(x0_pred, x0, k, train.actions[frames[:, :-1]].to(dev))
            for term in self.auxiliary:
                value = term(batch)
                total = total + term.weight * value
                logs[term.name] = float(value.detach())
        self.opt.zero_grad(set_to_none=True)
        total.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), tcfg.grad_clip)
        self.opt.step()
        with torch.no_grad():
            decay = min(tcfg.ema_decay, (1 + step) / (10 + step))
            for pe, pn in zip(self.ema.parameters(), self.net.parameters()):
                pe.lerp_(pn, 1 - decay)
        return {"lr": lr, "loss": float(loss.detach()), **logs}


def shaped_for(cfg: DiTConfig, dcfg: DiffusionConfig, lat: Latents) -> DiTConfig:
    """``cfg`` with the latents' slot count and width (they decide the token shape); refuses
    a diffusion window other than the DiT's."""
    s, d = lat.slots.shape[1:]
    if (s, d) != (cfg.num_slots, cfg.slot_dim):
        cfg = cfg.with_(num_slots=s, slot_dim=d)
    if dcfg.window != cfg.window:
        raise ValueError(f"the diffusion window ({dcfg.window}) and the DiT window "
                         f"({cfg.window}) differ")
    return cfg


def train_slotdit(latents: str | Path | list[str | Path], out: str | Path, cfg: DiTConfig,
                  dcfg: DiffusionConfig = DiffusionConfig(), tcfg: TrainConfig = TrainConfig(),
                  slot_checkpoint: str | Path | None = None,
                  val_latents: str | Path | None = None, val_every: int = 500,
                  ckpt_every: int = 500, log_every: int = 10, progress: bool = True,
                  max_minutes: float | None = None, init: str | Path | None = None,
                  device: str | torch.device = "cpu",
                  text_features: str | Path | None = None,
                  auxiliary: Sequence[AuxiliaryLoss] = (),
                  plan_scores: PlanScorer | None = None) -> dict[str, Any]:
    """Train (or resume, from ``out``'s train state) a SlotDiT on cached latents. ``init``
    fine-tunes: a SlotDiT checkpoint of the same architecture (or of a depth that divides
    this run's: its blocks repeated with closed gates, ``deepen_state``) and latents whose
    weights and latent map the run starts from (a fresh optimiser, step 0; a map of another
    ``latent_norm`` kind, or any map with a ``latent_gain`` other than 1, is fitted afresh,
    and the weights only give the network a start).
    ``latents`` may be several files of one slot model (e.g. oracle episodes and episodes
    that start after a random prefix), whose windows are drawn together. ``device``
    (``agents.device``): where the networks run; the latents stay on the CPU and each batch
    is moved there. ``text_features`` (``encode-text``): the text encoder's outputs read from
    that file, for a machine where the encoder is not installed. ``auxiliary``: the loss terms
    the config names (``IDMConsistency.from_config(tcfg)`` + ``ReadoutConsistency...``).
    ``plan_scores``: called at each validation with the EMA predictor and the training and
    validation latents; the scores it returns (e.g. the plans' action error through an IDM,
    ``plan_train`` / ``plan_val``) join the validation row, so the curve is in ``val.csv``."""
    dev = devices.resolve(device)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = latent_files(latents)
    lat = read_latents(files)
    cfg = shaped_for(cfg, dcfg, lat)
    text = text_encoder(tcfg, text_features)
    cfg = cfg.with_(text_dim=text.dim, text_tokens=text.max_tokens)
    init_depth, init_meta, init_fact = read_init(init, cfg, lat.spec)
    check_resume(out, cfg, tcfg, init_fact)
    train, val, n_val = train_and_validation(lat, val_latents, tcfg)
    # the longest validation episodes, so that the long horizons have samples
    val_eps = sorted(sorted(range(val.num_episodes), key=val.length)[-n_val:])
    windows = training_windows(train, cfg.window)
    norm = latent_map(init_meta, tcfg, train.slots).to(dev)
    cache = TextCache(text, train.instructions + val.instructions)
    net, ema = networks(cfg, tcfg.seed, init, init_depth, dev)
    diffusion = Diffusion(dcfg)
    check_auxiliary(tcfg, auxiliary)
    for term in auxiliary:
        term.bind(lat.spec, int(lat.actions.shape[1]), norm, diffusion, dev)
    opt = torch.optim.AdamW(net.parameters(), lr=tcfg.lr, weight_decay=0.0)
    step, wall, kept = resume(out, net, ema, opt)
    slot_model = (load_model(slot_checkpoint) if slot_checkpoint is not None
                  and lat.spec.get("representation") == "slots" else None)
    facts = {"latents_file": ", ".join(str(f) for f in files),
             "val_latents_file": str(val_latents or "held out"),
             "train_episodes": train.num_episodes,
             "val_episodes": n_val, "windows": int(len(windows)), "train": asdict(tcfg),
             "init": init_fact, **devices.describe(dev),
             **({"text_features_file": str(text_features)} if text_features else {})}
    val_pred = Predictor(ema, Diffusion(replace(dcfg, sampling_steps=tcfg.val_sampling_steps)),
                         text, norm, lat.spec)
    horizons = [f"{m}_{h}" for h in HORIZONS for m in ("mse", "n")]
    train_step = Stepper(net, ema, opt, diffusion, norm, cache, train, windows,
                         torch.arange(cfg.window), tcfg, tuple(auxiliary), dev,
                         None if kept else step)

    def do_validate(step: int) -> dict[str, Any]:
        ema.eval()
        row = validate(val_pred, val, val_eps, tcfg.seed, slot_model,
                       out / "pictures" / f"val_{step:06d}.png",
                       f"step {step}: true (top) vs predicted (bottom) frames", cache)
        return {**row, **(plan_scores(val_pred, train, val) if plan_scores else {})}

    def checkpoint(step: int, wall: float, last: dict[str, Any]) -> None:
        save_predictor(out, ema, dcfg, text, norm, lat.spec, **facts, steps=step,
                       wall_s=round(wall, 1), last_validation=last)
        save_state(out, tcfg, net, ema, opt, step, wall)

    net.train()
    return run_loop(out, "train-slotdit",
                    Schedule(tcfg.steps, val_every, ckpt_every, log_every, max_minutes),
                    train_step, do_validate, checkpoint, start=(step, wall),
                    train_fields=["lr", "loss"] + [term.name for term in auxiliary],
                    val_fields=["mse", "mse_matched", "mse_static", *horizons, "psnr", "ssim",
                                *(PLAN_FIELDS if plan_scores else ())],
                    describe=lambda r: ", ".join(f"{k} {v:.4f}" for k, v in r.items()
                                                 if k.startswith(("mse", "psnr"))),
                    progress=progress)

