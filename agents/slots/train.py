"""Train the stage-1 slot model on a generated dataset, resumably.

``train_slots`` loads the dataset's episodes into memory at the model's input size, then runs
Adam (linear warm-up, cosine decay, grad-norm clip) on random clips. Every ``val_every`` steps it
scores validation clips (``scoring.score``) and writes a slot-mask picture; every ``ckpt_every``
steps it writes the checkpoint (weights, config, training state) atomically. Logs: ``train.csv``
(step, wall seconds, losses, lr), ``val.csv`` (step, wall seconds, scores), and TensorBoard
events when ``tensorboard`` is installed. Running the same command again resumes from the last
checkpoint; the clip sampled at step ``k`` is the same either way.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents import checkpoint as ckpt
from agents import device as devices
from agents.slots.clips import EpisodeClips
from agents.slots.config import SlotConfig
from agents.slots.model import SlotModel
from agents.slots.pictures import slot_grid, write_png
from agents.slots.scoring import run_clips, score
from agents.training_loop import Schedule, run_loop

KIND = "slots"
FROZEN = ("encoder.backbone",)     # a DINOv2 backbone is loaded from its own folder


def lr_at(cfg: SlotConfig, step: int) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    span = max(cfg.total_steps - cfg.warmup_steps, 1)
    progress = min((step - cfg.warmup_steps) / span, 1.0)
    return cfg.min_lr + 0.5 * (cfg.lr - cfg.min_lr) * (1 + math.cos(math.pi * progress))


def save_model(folder: Path, model: SlotModel, **facts: Any) -> None:
    ckpt.save_weights(folder, model, exclude=FROZEN)
    ckpt.save_config(folder, KIND, asdict(model.cfg), method=model.cfg.method, **facts)


def load_model(folder: str | Path, dinov2: torch.nn.Module | None = None) -> SlotModel:
    """A slot model from a checkpoint folder, in eval mode."""
    meta = ckpt.read_config(folder, KIND)
    with ckpt.config_errors(folder, "slot"):
        cfg = SlotConfig.from_dict(meta["config"])
    model = SlotModel(cfg, dinov2)
    ckpt.load_weights(folder, model, strict_prefixes=FROZEN)
    return model.eval()


def validation_picture(model: SlotModel, clips: EpisodeClips, window: tuple[int, int],
                       length: int, path: Path, title: str) -> Path:
    frames, labels = clips.batch([window], length)
    recon, masks = run_clips(model, frames, seed=0)
    pic = slot_grid(frames[0].permute(0, 2, 3, 1).numpy(), recon[0].permute(0, 2, 3, 1).numpy(),
                    masks[0].numpy(), labels[0].numpy(), title=title)
    return write_png(path, pic)


def _train_and_validation(cfg: SlotConfig, data: str | Path, val_data: str | Path | None,
                          max_episodes: int | None, progress: bool
                          ) -> tuple[EpisodeClips, EpisodeClips]:
    """(train, validation) clips: ``val_data``'s, or the last 10% of the episodes held out."""
    train_clips = EpisodeClips.load(data, cfg, max_episodes, progress)
    if val_data is not None:
        return train_clips, EpisodeClips.load(val_data, cfg, None, progress)
    k = max(1, len(train_clips.frames) // 10)
    val = EpisodeClips(train_clips.frames[-k:], train_clips.labels[-k:],
                       train_clips.instructions[-k:], train_clips.source + " (held out)")
    return EpisodeClips(train_clips.frames[:-k], train_clips.labels[:-k],
                        train_clips.instructions[:-k], train_clips.source), val


def _resume(out: Path, model: SlotModel, opt: torch.optim.Optimizer) -> tuple[int, float]:
    """Load ``out``'s weights and train state: (step, wall seconds); (0, 0) for a new run."""
    state = ckpt.load_train_state(out)
    if state is None:
        return 0, 0.0
    ckpt.load_weights(out, model, strict_prefixes=FROZEN)
    opt.load_state_dict(state["optimizer"])
    return int(state["step"]), float(state["wall_s"])


def train_slots(cfg: SlotConfig, data: str | Path, out: str | Path,
                val_data: str | Path | None = None, val_every: int = 250,
                ckpt_every: int = 250, log_every: int = 10, val_clips: int = 64,
                max_episodes: int | None = None, max_minutes: float | None = None,
                progress: bool = True, dinov2: torch.nn.Module | None = None,
                device: str | torch.device = "cpu") -> dict[str, Any]:
    """Train (or resume) into ``out`` on ``device`` (agents.device; the clips stay on the
    CPU and each batch is moved there); returns the last validation scores."""
    dev = devices.resolve(device)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if (out / ckpt.CONFIG).exists():
        saved = ckpt.read_config(out, KIND)["config"]
        # extending a run (more total steps) is allowed; anything else is another run
        if SlotConfig.from_dict(saved).with_(total_steps=cfg.total_steps) != cfg:
            raise ValueError(f"{out} holds a run with another config; use a new --out or the "
                             f"same preset and overrides (saved: {json.dumps(saved)})")
    torch.manual_seed(cfg.seed)
    model = SlotModel(cfg, dinov2)
    train_clips, val = _train_and_validation(cfg, data, val_data, max_episodes, progress)
    windows = val.windows(cfg.clip_length)
    windows = [windows[i] for i in np.linspace(0, len(windows) - 1,
                                                min(val_clips, len(windows))).astype(int)]
    model.to(dev)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=cfg.lr)
    step, wall = _resume(out, model, opt)
    facts = {"data": str(data), "val_data": str(val_data) if val_data else "held out",
             "train_frames": train_clips.num_frames, "train_episodes": len(train_clips.frames),
             **devices.describe(dev)}
    save_model(out, model, **facts, steps=step, wall_s=wall)
    losses = ["loss", "image_loss", "feature_loss", "mask_loss"]

    def train_step(step: int) -> dict[str, float]:
        rng = np.random.default_rng([cfg.seed, step])
        frames, labels = train_clips.batch(
            train_clips.sample(rng, cfg.batch_size, cfg.clip_length), cfg.clip_length)
        gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step)
        lr = lr_at(cfg, step)
        for g in opt.param_groups:
            g["lr"] = lr
        frames, labels = frames.to(dev), labels.to(dev)
        result = model(frames, labels if cfg.mask_supervision else None, gen,
                       preprocessed=True,
                       order=cfg.warmup_order if step < cfg.fixed_order_steps else "matched")
        opt.zero_grad(set_to_none=True)
        result["loss"].backward()
        torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip)
        opt.step()
        return {"lr": lr, **{k: float(result[k].detach()) for k in losses if k in result}}

    def validate(step: int) -> dict[str, Any]:
        scores = score(model, val, windows, cfg.clip_length, seed=cfg.seed)
        title = (f"step {step}  FG-ARI {scores['fg_ari']:.3f}  mBO {scores['mbo']:.3f}  "
                 f"PSNR {scores['psnr']:.1f} dB  owned {scores['objects_owned']:.2f}  "
                 f"({cfg.method})")
        validation_picture(model, val, windows[0], cfg.clip_length,
                           out / "pictures" / f"val_{step:06d}.png", title)
        validation_picture(model, val, windows[0], cfg.clip_length, out / "val_latest.png", title)
        return scores

    def checkpoint(step: int, wall: float, last: dict[str, Any]) -> None:
        save_model(out, model, **facts, steps=step, wall_s=round(wall, 1),
                   last_validation=last)
        ckpt.save_train_state(out, {"optimizer": opt.state_dict(), "step": step, "wall_s": wall})

    model.train()
    return run_loop(out, "train-slots",
                    Schedule(cfg.total_steps, val_every, ckpt_every, log_every, max_minutes),
                    train_step, validate, checkpoint, start=(step, wall),
                    train_fields=["lr", *losses],
                    val_fields=["fg_ari", "fg_ari_video", "mbo", "miou", "psnr",
                                "objects_owned", "clips_all_owned"],
                    describe=lambda s: (f"FG-ARI {s['fg_ari']:.3f} (video {s['fg_ari_video']:.3f})"
                                        f" mBO {s['mbo']:.3f} PSNR {s['psnr']:.1f} owned "
                                        f"{s['objects_owned']:.2f}"),
                    tensorboard=True, progress=progress)
