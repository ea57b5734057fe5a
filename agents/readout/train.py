"""Train a ``StateReadout`` on a dataset's slot latents and state latents (resumable) and score
it as the agent uses it: each object's slot chosen by name, its position error in centimetres.

The two latents files must come from the same dataset (same ``source``, the same frames):
``encode-latents --slots CHECKPOINT`` and ``encode-latents --state`` of one ``generate``
output. The learning rate follows a cosine from ``lr`` to 0 over ``steps``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from agents import checkpoint as ckpt
from agents.latents import Latents
from agents.readout.model import (
    CM,
    KIND,
    ReadoutConfig,
    StateReadout,
    choose,
    match,
    save_readout,
    state_targets,
)
from agents.training_loop import Schedule, run_loop


def paired(slots_file: str | Path, state_file: str | Path) -> tuple[Latents, Latents]:
    """Slot and state latents of the same frames, checked."""
    img, st = Latents.load(slots_file), Latents.load(state_file)
    if img.spec.get("representation") != "slots" or st.spec.get("representation") != "state":
        raise ValueError(f"need image-slot latents and state latents, got "
                         f"{img.spec.get('representation')!r} ({slots_file}) and "
                         f"{st.spec.get('representation')!r} ({state_file})")
    if img.spec.get("source") != st.spec.get("source") or not torch.equal(img.offsets,
                                                                          st.offsets):
        raise ValueError(f"{slots_file} and {state_file} are not of the same frames (sources "
                         f"{img.spec.get('source')!r} and {st.spec.get('source')!r}, "
                         f"{len(img.slots)} and {len(st.slots)} frames)")
    return img, st


@torch.no_grad()
def evaluate(model: StateReadout, img: Latents, st: Latents, chunk: int = 1024
             ) -> dict[str, float]:
    """Position error (cm) of each object's slot chosen by name, as at run time; the effector
    apart from the blocks; and the error of always guessing the mean position, for scale."""
    names = model.cfg.names
    errs, mean_errs, eff = [], [], []
    for i in range(0, len(img.slots), chunk):
        pose, logits = model(img.slots[i:i + chunk].float())
        tpose, tname = state_targets(st.slots[i:i + chunk], names)
        chosen = choose(logits, tname)
        got = torch.gather(pose, 1, torch.as_tensor(chosen)[..., None].expand(-1, -1, 4))
        d = ((got[..., :2] - tpose[..., :2]) * CM).norm(dim=-1)        # (B, K), cm
        is_eff = tname == names.index("effector")
        errs.append(d[~is_eff])
        eff.append(d[is_eff])
        mean_errs.append((tpose[..., :2] * CM).norm(dim=-1)[~is_eff])
    blocks, effector = torch.cat(errs), torch.cat(eff)
    return {"block_cm_median": float(blocks.median()), "block_cm_mean": float(blocks.mean()),
            "block_cm_p90": float(blocks.quantile(0.9)),
            "block_within_1cm": float((blocks < 1.0).float().mean()),
            "effector_cm_median": float(effector.median()),
            "effector_cm_mean": float(effector.mean()),
            "centre_guess_cm_mean": float(torch.cat(mean_errs).mean()),
            "frames": int(len(img.slots))}


def train_readout(slots_latents: str | Path, state_latents: str | Path, out: str | Path,
                  val_slots: str | Path | None = None, val_state: str | Path | None = None,
                  steps: int = 4000, batch_size: int = 256, lr: float = 1e-3,
                  pose_weight: float = 5.0, hidden: int = 256, depth: int = 3,
                  val_every: int = 500, seed: int = 0, progress: bool = True,
                  max_minutes: float | None = None) -> dict[str, Any]:
    """Train (or resume) a readout; without validation latents the last 10% of the episodes
    are held out."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    img, st = paired(slots_latents, state_latents)
    if (val_slots is None) != (val_state is None):
        raise ValueError("give both validation latents (slots and state) or neither")
    if val_slots is not None:
        vimg, vst = paired(val_slots, val_state)
    else:
        (img, vimg), (st, vst) = img.held_out(), st.held_out()
    names = tuple(st.spec["names"])
    cfg = ReadoutConfig(slot_dim=int(img.slots.shape[-1]), names=names, hidden=hidden,
                        depth=depth)
    torch.manual_seed(seed)
    model = StateReadout(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    step, wall = 0, 0.0
    state = ckpt.load_train_state(out)
    if state is not None:
        done = ckpt.read_config(out, KIND)
        if tuple(done["config"].get("names", ())) != names or \
                done.get("slot_checkpoint") != img.spec.get("slot_checkpoint"):
            raise ValueError(f"{out} holds a readout of other latents; use a new --out")
        ckpt.load_weights(out, model)
        opt.load_state_dict(state["optimizer"])
        step, wall = int(state["step"]), float(state["wall_s"])
    slot_ckpt = img.spec.get("slot_checkpoint", "")
    facts = {"slot_checkpoint": slot_ckpt,
             "slot_weights_sha256": (ckpt.weights_digest(slot_ckpt)
                                     if slot_ckpt and Path(slot_ckpt).is_dir() else None),
             "latents": {k: st.spec.get(k) for k in ("representation", "names", "num_slots",
                                                     "slot_dim", "source")},
             "slots_latents_file": str(slots_latents), "state_latents_file": str(state_latents),
             "train_frames": int(len(img.slots)), "lr": lr, "batch_size": batch_size,
             "pose_weight": pose_weight, "seed": seed}
    targets = state_targets(st.slots, names)

    def train_step(step: int) -> dict[str, float]:
        for group in opt.param_groups:
            group["lr"] = lr * 0.5 * (1 + math.cos(math.pi * step / steps))
        rows = torch.as_tensor(np.random.default_rng([seed, step]).integers(
            0, len(img.slots), batch_size))
        tpose, tname = targets[0][rows], targets[1][rows]
        pose, logits = model(img.slots[rows].float())
        slot_of = torch.as_tensor(match(pose, logits, tpose, tname, pose_weight))  # (B, K)
        labels = torch.full(logits.shape[:2], model.none_index, dtype=torch.int64)
        labels.scatter_(1, slot_of, tname)
        got = torch.gather(pose, 1, slot_of[..., None].expand(-1, -1, pose.shape[-1]))
        is_eff = (tname == names.index("effector"))[..., None]
        pose_err = (got - tpose).abs()
        pose_err = torch.where(is_eff, pose_err * torch.tensor([1.0, 1.0, 0.0, 0.0]),
                               pose_err)            # the effector has no yaw to learn
        loss = F.cross_entropy(logits.flatten(0, 1), labels.flatten()) + \
            pose_weight * pose_err.sum(-1).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return {"loss": float(loss.detach())}

    def validate(step: int) -> dict[str, Any]:
        model.eval()
        scores = evaluate(model, vimg, vst)
        model.train()
        return scores

    def checkpoint(step: int, wall: float, last: dict[str, Any]) -> None:
        save_readout(out, model, **facts, steps=step, wall_s=round(wall, 1), validation=last)
        ckpt.save_train_state(out, {"optimizer": opt.state_dict(), "step": step, "wall_s": wall})

    return run_loop(out, "train-readout", Schedule(steps, val_every, max_minutes=max_minutes),
                    train_step, validate, checkpoint, start=(step, wall),
                    val_fields=["train_loss", "block_cm_median", "block_cm_mean",
                                "block_cm_p90", "block_within_1cm", "effector_cm_median",
                                "effector_cm_mean", "centre_guess_cm_mean", "frames"],
                    describe=lambda s: (f"blocks {s['block_cm_median']:.2f} cm median, "
                                        f"effector {s['effector_cm_median']:.2f} cm"),
                    progress=progress)
