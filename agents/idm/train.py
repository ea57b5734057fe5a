"""Train the inverse dynamics model on cached latents and score it on held-out transitions.

LanguageTable: every pair of consecutive frames (t, t + 1) of an episode with the action taken
at t (the 2-D end-effector delta). The score is the held-out MSE against a mean predictor (the
training actions' mean), as a ratio: below 1 the IDM has learned something.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from agents import checkpoint as ckpt
from agents.csvlog import CsvLog
from agents.idm.model import IDMConfig, InverseDynamics
from agents.slotdit.latents import Latents

KIND = "idm"


def transitions(lat: Latents) -> np.ndarray:
    """Global frame indices t with t + 1 in the same episode."""
    return np.concatenate([np.arange(int(lat.offsets[e]), int(lat.offsets[e + 1]) - 1)
                           for e in range(lat.num_episodes) if lat.length(e) >= 2])


def batch(lat: Latents, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    t = torch.as_tensor(idx)
    slots = torch.stack([lat.slots[t], lat.slots[t + 1]], 1)
    return slots, lat.actions[t][:, None]


@torch.no_grad()
def evaluate(model: InverseDynamics, lat: Latents, mean_action: torch.Tensor,
             chunk: int = 512) -> dict[str, float]:
    idx = transitions(lat)
    err, base = [], []
    for i in range(0, len(idx), chunk):
        slots, actions = batch(lat, idx[i:i + chunk])
        pred = model(slots)
        err.append(((pred - actions) ** 2).sum(-1).flatten())
        base.append(((mean_action - actions) ** 2).sum(-1).flatten())
    mse, mse_mean = float(torch.cat(err).mean()), float(torch.cat(base).mean())
    return {"mse": mse, "mean_predictor_mse": mse_mean, "ratio": mse / max(mse_mean, 1e-12),
            "transitions": int(len(idx))}


def save_idm(folder: Path, model: InverseDynamics, spec: dict, **facts: Any) -> None:
    ckpt.save_weights(folder, model)
    ckpt.save_config(folder, KIND, asdict(model.cfg), latents=spec, **facts)


def load_idm(folder: str | Path) -> InverseDynamics:
    meta = ckpt.read_config(folder, KIND)
    try:
        cfg = IDMConfig.from_dict(meta["config"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ckpt.CheckpointError(f"checkpoint {folder}: bad IDM config: {exc}") from exc
    model = InverseDynamics(cfg)
    ckpt.load_weights(folder, model)
    return model.eval()


def train_idm(latents: str | Path, out: str | Path, cfg: IDMConfig | None = None,
              steps: int = 3000, batch_size: int = 64, lr: float = 1e-4, grad_clip: float = 0.05,
              val_latents: str | Path | None = None, val_every: int = 500, seed: int = 0,
              progress: bool = True, max_minutes: float | None = None) -> dict[str, Any]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lat = Latents.load(latents)
    if val_latents is not None:
        train, val = lat, Latents.load(val_latents)
    else:
        k = max(1, lat.num_episodes // 10)
        train = lat.split(list(range(lat.num_episodes - k)))
        val = lat.split(list(range(lat.num_episodes - k, lat.num_episodes)))
    s, d = lat.slots.shape[1:]
    cfg = (cfg or IDMConfig()).with_(num_slots=s, slot_dim=d, action_dim=lat.actions.shape[1])
    torch.manual_seed(seed)
    model = InverseDynamics(cfg)
    idx = transitions(train)
    model.set_action_stats(train.actions[torch.as_tensor(idx)])
    mean_action = train.actions[torch.as_tensor(idx)].mean(0)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    step, wall = 0, 0.0
    state = ckpt.load_train_state(out)
    if state is not None:
        ckpt.load_weights(out, model)
        opt.load_state_dict(state["optimizer"])
        step, wall = int(state["step"]), float(state["wall_s"])
    facts = {"latents_file": str(latents), "val_latents_file": str(val_latents or "held out"),
             "train_transitions": int(len(idx)), "lr": lr, "batch_size": batch_size,
             "grad_clip": grad_clip, "seed": seed}
    vlog = CsvLog(out / "val.csv", ["step", "wall_s", "mse", "mean_predictor_mse", "ratio",
                                    "transitions", "train_loss"])
    last: dict[str, Any] = {}
    deadline = None if max_minutes is None else time.monotonic() + 60 * max_minutes
    bar = tqdm(total=steps, initial=step, desc="train-idm", unit="step", disable=not progress)
    loss = torch.zeros(())
    try:
        while step < steps and (deadline is None or time.monotonic() < deadline):
            t0 = time.monotonic()
            rng = np.random.default_rng([seed, step])
            slots, actions = batch(train, idx[rng.integers(0, len(idx), batch_size)])
            loss = model.loss(slots, actions)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
            opt.step()
            step += 1
            wall += time.monotonic() - t0
            bar.update(1)
            if step % val_every == 0 or step == steps:
                model.eval()
                last = evaluate(model, val, mean_action)
                model.train()
                vlog.write({"step": step, "wall_s": round(wall, 1),
                            "train_loss": float(loss.detach()), **last})
                bar.set_postfix(ratio=f"{last['ratio']:.3f}")
                save_idm(out, model, lat.spec, **facts, steps=step, wall_s=round(wall, 1),
                         validation=last)
                ckpt.save_train_state(out, {"optimizer": opt.state_dict(), "step": step,
                                            "wall_s": wall})
        if not last:
            model.eval()
            last = evaluate(model, val, mean_action)
        save_idm(out, model, lat.spec, **facts, steps=step, wall_s=round(wall, 1),
                 validation=last)
        ckpt.save_train_state(out, {"optimizer": opt.state_dict(), "step": step, "wall_s": wall})
    finally:
        bar.close()
        vlog.close()
    return {"step": step, "wall_s": wall, **last}
