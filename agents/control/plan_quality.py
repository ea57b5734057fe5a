"""Offline score of a predictor's plans, as the closed-loop agent acts on them, before any
episode runs: from frames of held-out episodes, SlotDiT plans the next ``horizon`` slot sets,
the IDM turns them into actions (``plan_actions``, as the agent does), and these are compared
with the actions the oracle really took from there.

Scores are relative to the mean action (the IDM's training mean): ``plan`` is the plan
actions' MSE over it (1.0: no better than always pushing the mean delta), ``true_slots`` the
same for the IDM on the episode's true future slots (the upper bound). ``direction`` is the
fraction of plans whose summed action points within 45 degrees of the oracle's summed action,
``magnitude`` the ratio of mean action sizes (plan over oracle). ``step_cosine`` is, for each
step of the plan, the mean cosine between its action and the oracle's at that step, for the
plans and (``true_step_cosine``) for the IDM on the true future slots: a plan whose first
actions carry the summed direction can still point anywhere by its last. ``python -m agents
eval-plans``.

``instruction_preference`` asks whether the predictor's text evidence (the diffusion classifier
that the agent's ``select=text`` picks plans by) reads the instruction on true futures
(``bench/text_evidence.py``).
"""

from __future__ import annotations

import math
import time
from typing import Any

import torch
import torch.nn.functional as F

from agents.checkpoint import CheckpointError
from agents.control.agent import plan_actions
from agents.control.experimental import SELECT, pick_candidates
from agents.latents import Latents
from agents.readout.model import position_errors


def start_frames(lat: Latents, horizon: int, every: int,
                 episodes: int | None = None) -> list[tuple[int, int]]:
    """(episode, frame) pairs: frames 0, every, 2 every, ... of each episode (the first
    ``episodes``, or all) that have ``horizon`` recorded actions after them."""
    n = lat.num_episodes if episodes is None else min(episodes, lat.num_episodes)
    return [(e, t) for e in range(n) for t in range(0, lat.length(e) - horizon, every)]


def frame_rows(lat: Latents, starts: list[tuple[int, int]], frames: int) -> torch.Tensor:
    """Rows of ``lat``'s frame arrays (B, frames): each start's frame and the ``frames - 1``
    after it."""
    index = torch.tensor([int(lat.offsets[e]) + t for e, t in starts])
    return index[:, None] + torch.arange(frames)


def check_slot_layouts(predictor, idm, lat: Latents) -> None:
    """Refuse a predictor, IDM and latents of different (slots, slot dim)."""
    layouts = {"predictor": (predictor.spec.get("num_slots"), predictor.spec.get("slot_dim")),
               "idm": (idm.cfg.num_slots, idm.cfg.slot_dim),
               "latents": tuple(lat.slots.shape[1:])}
    if len(set(layouts.values())) > 1:
        raise CheckpointError(f"eval-plans: the predictor, the IDM and the latents have "
                              f"different (slots, slot dim): {layouts}")


def _check(predictor, idm, lat: Latents) -> None:
    """Refuse a predictor, IDM and latents of different slot layouts, or of open-loop plans."""
    check_slot_layouts(predictor, idm, lat)
    if predictor.spec.get("representation") != lat.spec.get("representation"):
        raise CheckpointError(f"eval-plans: the predictor was trained on "
                              f"{predictor.spec.get('representation')!r} latents, these are "
                              f"{lat.spec.get('representation')!r}")
    stride = int(predictor.spec.get("frame_stride", 1))
    if stride != 1:
        raise CheckpointError(f"eval-plans scores closed-loop plans of every frame; this "
                              f"predictor was trained on every {stride}th frame (open loop)")
    if idm.cfg.frames != 2 or idm.cfg.action_dim != lat.actions.shape[1]:
        raise CheckpointError(f"eval-plans needs an IDM of frame pairs to {lat.actions.shape[1]}-D "
                              f"actions (the latents'); this one maps {idm.cfg.frames} frames "
                              f"to {idm.cfg.action_dim}-D")


def quick_plan_scores(predictor, idm, lat: Latents, episodes: int, horizon: int = 9,
                      seed: int = 0) -> dict[str, Any]:
    """``score_plans`` at one plan per start, starts ``horizon`` apart, on the first
    ``episodes`` episodes of ``lat``: the cheap score a training run or a burst logs as it
    goes (the plan's error over the mean action's and the upper bound, direction, size)."""
    s = score_plans(predictor, idm, lat, horizon, samples=1, every=horizon, seed=seed,
                    episodes=min(episodes, lat.num_episodes))
    return {k: s[k] for k in ("plan", "true_slots", "direction", "magnitude", "starts",
                              "episodes")}


@torch.no_grad()
def score_plans(predictor, idm, lat: Latents, horizon: int = 9, samples: int = 3,
                every: int = 9, guidance_scale: float | None = None, seed: int = 0,
                batch_size: int = 64, readout=None,
                episodes: int | None = None, candidates: int = 1,
                select: str = "medoid") -> dict[str, Any]:
    """Scores (see the module doc) over ``samples`` plans from each start frame of the first
    ``episodes`` episodes (None: all; e.g. a training set's first few, to compare with held-out
    ones). With ``candidates`` N > 1 each plan is the one of N that ``select`` picks, as the
    agent's options of those names do, and ``best_of_candidates`` scores the one nearest the
    oracle's actions (what a perfect pick would reach)."""
    if horizon < 1 or samples < 1 or every < 1 or (episodes is not None and episodes < 1):
        raise ValueError(f"horizon, samples, every and episodes must be >= 1, got {horizon}, "
                         f"{samples}, {every}, {episodes}")
    if candidates < 1 or select not in SELECT:
        raise ValueError(f"candidates must be >= 1 and select one of {', '.join(SELECT)}, got "
                         f"{candidates}, {select!r}")
    _check(predictor, idm, lat)
    starts = start_frames(lat, horizon, every, episodes)
    if not starts:
        raise ValueError(f"no episode in the latents has more than {horizon} frames")
    begin = time.perf_counter()
    steps = frame_rows(lat, starts, horizon + 1)                          # (B, H + 1)
    true = lat.slots[steps]                                               # (B, H + 1, S, D)
    oracle = lat.actions[steps[:, :-1]]                                   # (B, H, A)
    words = [lat.instructions[e] for e, _ in starts]
    base = ((oracle - idm.action_mean) ** 2).mean()
    on_true = plan_actions(idm, true[:, 0], true[:, 1:])
    from_true = ((on_true - oracle) ** 2).mean() / base
    gen = torch.Generator().manual_seed(seed)
    errors, aligned, sizes, steps_cos, places, best_errors = [], [], [], [], [], []
    n = candidates
    still = None
    if readout is not None:
        still = position_errors(readout, true[:, :1].expand(-1, horizon, -1, -1), true[:, 1:])
    for _ in range(samples):
        for lo in range(0, len(starts), batch_size):
            hi = min(lo + batch_size, len(starts))
            ctx = true[lo:hi, :1].repeat_interleave(n, 0)                 # (b N, 1, S, D)
            texts = [w for w in words[lo:hi] for _ in range(n)]
            futures = predictor.rollout(ctx, horizon, texts, guidance_scale, gen)
            acts = plan_actions(idm, ctx[:, 0], futures)
            ref = oracle[lo:hi]
            if n > 1:
                each = acts.unflatten(0, (hi - lo, n))                        # (b, N, H, A)
                best_errors.append(((each - ref[:, None]) ** 2).mean((2, 3)).min(1).values)
                pick = pick_candidates(predictor, select, ctx, futures, each, texts, gen)
                rows = torch.arange(hi - lo) * n + pick
                acts, futures = acts[rows], futures[rows]
            errors.append(((acts - ref) ** 2).mean((1, 2)))
            cos = F.cosine_similarity(acts.sum(1), ref.sum(1), dim=-1)
            aligned.append(cos > math.cos(math.pi / 4))
            steps_cos.append(F.cosine_similarity(acts, ref, dim=-1))
            sizes.append(torch.stack([acts.norm(dim=-1).mean(1), ref.norm(dim=-1).mean(1)], 1))
            if readout is not None:
                places.append(position_errors(readout, futures, true[lo:hi, 1:]))
    size = torch.cat(sizes).mean(0)
    where = {}
    if readout is not None:
        cm = torch.cat(places).mean(0)                                    # (H, K)
        eff = readout.cfg.names.index("effector")
        blocks = [i for i in range(cm.shape[1]) if i != eff]
        where = {"effector_cm": [round(c, 2) for c in cm[:, eff].tolist()],
                 "blocks_cm": [round(c, 2) for c in cm[:, blocks].mean(1).tolist()],
                 "effector_cm_static": [round(c, 2) for c in still.mean(0)[:, eff].tolist()]}
    return {"starts": len(starts), "episodes": len({e for e, _ in starts}),
            "samples": samples, "horizon": horizon,
            "mean_action_mse": base.item(), "true_slots": from_true.item(),
            "plan": (torch.cat(errors).mean() / base).item(),
            "direction": torch.cat(aligned).float().mean().item(),
            "magnitude": (size[0] / size[1]).item(),
            "step_cosine": [round(c, 3) for c in torch.cat(steps_cos).mean(0).tolist()],
            "true_step_cosine": [round(c, 3) for c in
                                 F.cosine_similarity(on_true, oracle, dim=-1).mean(0).tolist()],
            **where,
            **({"candidates": n, "select": select,
                "best_of_candidates": (torch.cat(best_errors).mean() / base).item()}
               if n > 1 else {}),
            "seconds": round(time.perf_counter() - begin, 1)}


def instruction_preference(predictor, lat: Latents, every: int = 9,
                           seed: int = 0) -> dict[str, Any]:
    """Does the predictor's text evidence read the instruction? On the true future of windows
    starting every ``every`` frames (frame 0 observed, the rest as the plan), the share of those
    whose own instruction has higher ``text_evidence`` than the next episode's (where that one
    differs), and the mean evidence of each; one noise draw for both instructions."""
    window = predictor.diffusion.cfg.window
    starts = start_frames(lat, window - 1, every)
    if len(starts) < 2:
        raise ValueError(f"need at least 2 windows of {window} frames, got {len(starts)}")
    true = lat.slots[frame_rows(lat, starts, window)]
    own = [lat.instructions[e] for e, _ in starts]
    other = [lat.instructions[(e + 1) % lat.num_episodes] for e, _ in starts]
    differ = torch.tensor([a != b for a, b in zip(own, other)])
    if not differ.any():
        raise ValueError("every window has the same instruction; nothing to compare")

    def evidence(words):
        return predictor.text_evidence(true[:, :1], true[:, 1:], words,
                                       torch.Generator().manual_seed(seed))

    e_own, e_other = evidence(own), evidence(other)
    return {"windows": len(starts), "compared": int(differ.sum()),
            "own_higher": (e_own > e_other)[differ].float().mean().item(),
            "mean_own": e_own.mean().item(), "mean_other": e_other[differ].mean().item()}
