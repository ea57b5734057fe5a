"""Train the inverse dynamics model on cached latents and score it on held-out transitions.

Pairs (``pairs``):

- ``consecutive`` (LanguageTable): every pair of consecutive frames (t, t + 1) of an episode with
  the action taken at t (the 2-D end-effector delta).
- ``first_last`` (CLIPort): the first frame of each pick-and-place (the rows carrying one
  action value) and the frame after it, where the place has settled (the next one's first, or
  the episode's final row), with that action (pick + place; the model standardises it).
- ``first_ahead`` (CLIPort, as the open-loop agent reads its plans): the first frame of each
  pick-and-place and the frame ``ahead`` frames later (the episode's final row where that is
  past the end: the settled scene rests), with that action. The agent's IDM reads (current,
  the plan's last frame), ``horizon`` frames ahead, where the place may not have settled yet
  or the next pick may be under way: frames that ``first_last`` pairs never show.
- ``auto``: ``first_last`` when the action has 6 or more values (CLIPort's pick and place),
  else ``consecutive``.

The score is the held-out MSE against a mean predictor (the training actions' mean), as a
ratio: below 1 the IDM has learned something.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents import checkpoint as ckpt
from agents import device as devices
from agents.idm.model import IDMConfig, InverseDynamics
from agents.latents import Latents, latent_files
from agents.training_loop import Schedule, run_loop

KIND = "idm"


PAIRS = ("auto", "consecutive", "first_last", "first_ahead")


def resolve_pairs(pairs: str, action_dim: int) -> str:
    if pairs not in PAIRS:
        raise ValueError(f"unknown pairs {pairs!r}; valid: {', '.join(PAIRS)}")
    if pairs == "auto":
        return "first_last" if action_dim >= 6 else "consecutive"
    return pairs


def check_ahead(pairs: str, ahead: int | None) -> None:
    """Refuse ``ahead`` without ``first_ahead`` pairs, or those pairs without it."""
    if (pairs == "first_ahead") != (ahead is not None):
        raise ValueError(f"first_ahead pairs need ahead (frames), and only they take it; got "
                         f"pairs {pairs!r}, ahead {ahead!r}")
    if ahead is not None and ahead < 1:
        raise ValueError(f"ahead must be at least 1 frame, got {ahead}")


def transitions(lat: Latents, pairs: str = "consecutive", ahead: int | None = None) -> np.ndarray:
    """(K, 2) global frame indices (a, b) of the IDM's input frames; the action is row a's."""
    check_ahead(pairs, ahead)
    rows = []
    for e in range(lat.num_episodes):
        lo, hi = int(lat.offsets[e]), int(lat.offsets[e + 1])
        if hi - lo < 2:
            continue
        if pairs == "consecutive":
            t = np.arange(lo, hi - 1)
            rows.append(np.stack([t, t + 1], 1))
            continue
        acts = lat.actions[lo:hi].numpy()
        starts = np.r_[0, np.flatnonzero(np.any(acts[1:] != acts[:-1], axis=1)) + 1]
        # a run's first frame, and the first frame after it: where its place has settled
        # (the episode's last row, after the last place, starts no pair); or ``ahead`` later
        first = starts[:-1]
        later = starts[1:] if ahead is None else np.minimum(first + ahead, hi - lo - 1)
        rows.append(np.stack([first, later], 1) + lo)
    if not rows:
        raise ValueError("no episode has two frames to pair")
    return np.concatenate(rows)


def batch(lat: Latents, idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    a, b = torch.as_tensor(idx[:, 0]), torch.as_tensor(idx[:, 1])
    slots = torch.stack([lat.slots[a], lat.slots[b]], 1)
    return slots, lat.actions[a][:, None]


@torch.no_grad()
def evaluate(model: InverseDynamics, lat: Latents, mean_action: torch.Tensor,
             pairs: str = "consecutive", chunk: int = 512,
             ahead: int | None = None) -> dict[str, float]:
    idx = transitions(lat, pairs, ahead)
    err, base = [], []
    for i in range(0, len(idx), chunk):
        slots, actions = batch(lat, idx[i:i + chunk])
        pred = model(slots.to(mean_action.device)).cpu()
        err.append(((pred - actions) ** 2).sum(-1).flatten())
        base.append(((mean_action.cpu() - actions) ** 2).sum(-1).flatten())
    mse, mse_mean = float(torch.cat(err).mean()), float(torch.cat(base).mean())
    return {"mse": mse, "mean_predictor_mse": mse_mean, "ratio": mse / max(mse_mean, 1e-12),
            "transitions": int(len(idx))}


def save_idm(folder: Path, model: InverseDynamics, spec: dict, **facts: Any) -> None:
    ckpt.save_weights(folder, model)
    ckpt.save_config(folder, KIND, asdict(model.cfg), latents=spec, **facts)


def load_idm(folder: str | Path) -> InverseDynamics:
    meta = ckpt.read_config(folder, KIND)
    with ckpt.config_errors(folder, "IDM"):
        cfg = IDMConfig.from_dict(meta["config"])
    model = InverseDynamics(cfg)
    ckpt.load_weights(folder, model)
    model.pairing = {"pairs": meta.get("pairs", "consecutive"), "ahead": meta.get("ahead")}
    return model.eval()


def _init_from(model: InverseDynamics, init: str | Path, spec: dict[str, Any]) -> dict[str, Any]:
    """Load the weights (and action statistics) of an IDM to fine-tune, checked against this
    run's architecture and latents."""
    meta = ckpt.read_init(init, KIND, asdict(model.cfg), spec,
                          ("representation", "names", "num_slots", "slot_dim"))
    ckpt.load_weights(init, model)
    return ckpt.init_fact(init, meta)


def _resume(out: Path, model: InverseDynamics, opt: torch.optim.Optimizer, pairs: str,
            ahead: int | None, init: str | Path | None, init_fact: Any) -> tuple[int, float]:
    """Load ``out``'s weights and train state into the model and optimiser (refusing a run
    of other pairs or another init): (step, wall seconds); (0, 0) for a new run."""
    state = ckpt.load_train_state(out)
    if state is None:
        return 0, 0.0
    done = ckpt.read_config(out, KIND)
    done_pairs = done.get("pairs", "consecutive")
    if (done_pairs, done.get("ahead")) != (pairs, ahead):
        name = lambda p, a: p if a is None else f"{p} (ahead {a})"  # noqa: E731
        raise ValueError(f"{out} holds an IDM trained on "
                         f"{name(done_pairs, done.get('ahead'))} pairs, not "
                         f"{name(pairs, ahead)}; use a new --out")
    if done.get("init") != init_fact:
        raise ValueError(f"{out} was fine-tuned from another init than {init}; use a new "
                         f"--out")
    ckpt.load_weights(out, model)
    opt.load_state_dict(state["optimizer"])
    return int(state["step"]), float(state["wall_s"])


def train_idm(latents: str | Path | list[str | Path], out: str | Path,
              cfg: IDMConfig | None = None, steps: int = 3000, batch_size: int = 64,
              lr: float = 1e-4, grad_clip: float = 0.05,
              val_latents: str | Path | list[str | Path] | None = None, val_every: int = 500,
              seed: int = 0, progress: bool = True, max_minutes: float | None = None,
              pairs: str = "auto", init: str | Path | None = None,
              ahead: int | None = None, device: str | torch.device = "cpu") -> dict[str, Any]:
    """Train (or, with ``init``, fine-tune) an IDM, on ``device`` (agents.device; the latents
    stay on the CPU and each batch is moved there). ``latents`` may be several files, e.g. the
    dataset's true latents and ``imagine-latents`` plans made from them; transitions are drawn
    uniformly from all of them. Without ``val_latents`` the last 10% of each file's episodes are
    held out."""
    dev = devices.resolve(device)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = latent_files(latents)
    parts = [Latents.load(f) for f in files]
    lat = Latents.concat(parts)
    pairs = resolve_pairs(pairs, lat.actions.shape[1])
    if val_latents is not None:
        vfiles = latent_files(val_latents)
        train, val = lat, Latents.concat([Latents.load(f) for f in vfiles])
    else:
        splits = [p.held_out() for p in parts]
        train = Latents.concat([t for t, _ in splits])
        val = Latents.concat([v for _, v in splits])
    s, d = lat.slots.shape[1:]
    cfg = (cfg or IDMConfig()).with_(num_slots=s, slot_dim=d, action_dim=lat.actions.shape[1])
    torch.manual_seed(seed)
    model = InverseDynamics(cfg)
    idx = transitions(train, pairs, ahead)
    model.set_action_stats(train.actions[torch.as_tensor(idx[:, 0])])
    init_fact = _init_from(model, init, lat.spec) if init is not None else None
    model.to(dev)
    mean_action = train.actions[torch.as_tensor(idx[:, 0])].mean(0).to(dev)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    step, wall = _resume(out, model, opt, pairs, ahead, init, init_fact)
    facts = {"latents_file": ",".join(map(str, files)),
             "val_latents_file": (",".join(map(str, vfiles)) if val_latents is not None
                                  else "held out"),
             "pairs": pairs, **({"ahead": ahead} if ahead is not None else {}),
             "train_transitions": int(len(idx)), "lr": lr, "batch_size": batch_size,
             "grad_clip": grad_clip, "seed": seed, **devices.describe(dev),
             **({"init": init_fact} if init_fact else {})}

    def train_step(step: int) -> dict[str, float]:
        rng = np.random.default_rng([seed, step])
        slots, actions = batch(train, idx[rng.integers(0, len(idx), batch_size)])
        loss = model.loss(slots.to(dev), actions.to(dev))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
        opt.step()
        return {"loss": float(loss.detach())}

    def validate(step: int) -> dict[str, Any]:
        model.eval()
        scores = evaluate(model, val, mean_action, pairs, ahead=ahead)
        model.train()
        return scores

    def checkpoint(step: int, wall: float, last: dict[str, Any]) -> None:
        save_idm(out, model, lat.spec, **facts, steps=step, wall_s=round(wall, 1),
                 validation=last)
        ckpt.save_train_state(out, {"optimizer": opt.state_dict(), "step": step, "wall_s": wall})

    return run_loop(out, "train-idm", Schedule(steps, val_every, max_minutes=max_minutes),
                    train_step, validate, checkpoint, start=(step, wall),
                    train_fields=["loss"],
                    val_fields=["mse", "mean_predictor_mse", "ratio", "transitions",
                                "train_loss"],
                    describe=lambda s: f"held-out MSE {s['mse']:.3g}, ratio {s['ratio']:.3f}",
                    progress=progress)
