"""Offline score of CLIPort state plans by the task's own question, before any episode runs:
does the plan's final state put a block of the instruction's colour into a bowl of the
instruction's colour?

From the first frame of each pick-and-place of held-out episodes (every-frame state latents,
``agents.cliport_state``), the open-loop predictor plans as the agent does (``planned_frames``:
ceil(horizon / stride) sets, the last one ``stride * generated`` frames ahead) and the IDM reads
(first frame, the plan's last). Each plan is judged twice:

- ``plan``: the plan's last frame itself. An object's identity (kind, colour) is the observed
  frame's, its place the plan's (slot i continues object i). Success is the task's: more target
  blocks (the instruction's block colour) within ``POS_EPS`` (xy) of a target bowl (its bowl
  colour) than at the start. A failure is ``nothing_moved`` (no block or bowl moved
  ``MOVE_EPS``), ``wrong_block`` (the most moved object is not a target block still out of a
  bowl), ``wrong_bowl`` (it ends nearer a bowl of another colour than any target bowl) or
  ``positions_off`` (the right block, nearest a target bowl, but not within ``POS_EPS``).
- ``action``: the IDM's pick and place on it. The picked object is the block or bowl nearest
  the pick point within ``PICK_EPS`` (none: ``nothing_moved``), and the place point is judged
  against the bowls as the plan's block is.

The same split for the true future frames (``true``) is the sanity check: it should be all
success. ``text_swaps`` replans from the same starts with other captions (the colour words
swapped; the bowl or the block colour replaced by that of a distractor bowl or block in the
scene) and judges each plan by that caption and by the episode's own; ``caption_errors`` gives
the DiT's denoising error (v-MSE) on the true future under each caption and the null one.
``python -m agents eval-plans`` runs these on CLIPort latents.
"""

from __future__ import annotations

import re
import time
from collections import Counter
from typing import Any

import numpy as np
import torch

from agents import cliport_state
from agents.checkpoint import CheckpointError
from agents.control.agent import ControlConfig, planned_frames
from agents.control.plan_quality import check_slot_layouts
from agents.latents import Latents
from tasks.cliport.colors import COLORS
from tasks.cliport.instructions import instruction
from tasks.cliport.objects import BLOCK_SIZE_M
from tasks.cliport.rewards import POS_EPS, blocks_in_bowls

OUTCOMES = ("success", "wrong_block", "wrong_bowl", "positions_off", "nothing_moved")
MOVE_EPS = 0.02                         # m an object must move to count as moved
PICK_EPS = BLOCK_SIZE_M / 2 * 2 ** 0.5  # m from a block's centre to its corner
CAPTIONS = ("own", "swap", "bowl", "block")
_WORDS = re.compile(r"put the (\w+) blocks in a (\w+) bowl")
_RGB = np.array(list(COLORS.values()))
_NAMES = list(COLORS)


def instruction_colours(text: str) -> tuple[str, str]:
    """(block colour, bowl colour) of a put-block-in-bowl instruction."""
    m = _WORDS.fullmatch(text.strip().lower())
    if m is None or not set(m.groups()) <= set(COLORS):
        raise ValueError(f"not a put-block-in-bowl instruction: {text!r}")
    return m.group(1), m.group(2)


def scene(frame: np.ndarray) -> tuple[list[str | None], list[str | None]]:
    """Kinds (block, bowl, effector; None for an unused slot) and colour names (the palette's
    nearest RGB; None for the tip and unused slots) of one frame's slots (S, D)."""
    kinds, colours = [], []
    for row in np.asarray(frame):
        one_hot = row[3:6]
        kind = cliport_state.KINDS[int(one_hot.argmax())] if one_hot.max() > 0.5 else None
        kinds.append(kind)
        near = _NAMES[int(((_RGB - row[6:9]) ** 2).sum(1).argmin())]
        colours.append(near if kind in ("block", "bowl") else None)
    return kinds, colours


def positions(frames: np.ndarray) -> np.ndarray:
    """Slots (..., S, D) -> the xy (..., S, 2) in metres."""
    scale, centre = np.array(cliport_state.SCALE[:2]), np.array(cliport_state.CENTRE[:2])
    return np.asarray(frames)[..., :2] * scale + centre


def _targets(kinds, colours, text: str) -> tuple[list[int], list[int], list[int]]:
    """Slots of the target blocks, the target bowls and the other bowls under ``text``."""
    block, bowl = instruction_colours(text)
    blocks = [i for i, (k, c) in enumerate(zip(kinds, colours)) if k == "block" and c == block]
    bowls = [i for i, (k, c) in enumerate(zip(kinds, colours)) if k == "bowl" and c == bowl]
    others = [i for i, k in enumerate(kinds) if k == "bowl" and i not in bowls]
    return blocks, bowls, others


def _inside(xy: np.ndarray, blocks: list[int], bowls: list[int]) -> dict[int, bool]:
    return blocks_in_bowls({i: xy[i] for i in blocks}, {j: xy[j] for j in bowls})


def _where(point: np.ndarray, xy: np.ndarray, bowls: list[int], others: list[int]) -> str:
    """success / wrong_bowl / positions_off for a block (or place point) at ``point``."""
    near = min(np.linalg.norm(xy[j] - point) for j in bowls)
    other = min((np.linalg.norm(xy[j] - point) for j in others), default=np.inf)
    if near < POS_EPS:
        return "success"
    return "wrong_bowl" if other < near else "positions_off"


def plan_outcome(kinds, colours, start: np.ndarray, final: np.ndarray, text: str) -> str:
    """The ``plan`` judgement (module doc) of a plan from slots ``start`` to ``final`` (S, D)
    under instruction ``text``; ``no_target`` where the scene has no block or bowl it names."""
    blocks, bowls, others = _targets(kinds, colours, text)
    if not blocks or not bowls:
        return "no_target"
    a, b = positions(start), positions(final)
    before, after = _inside(a, blocks, bowls), _inside(b, blocks, bowls)
    if sum(after.values()) > sum(before.values()):
        return "success"
    objects = [i for i, k in enumerate(kinds) if k in ("block", "bowl")]
    moved = np.linalg.norm(b[objects] - a[objects], axis=1)
    if moved.max() < MOVE_EPS:
        return "nothing_moved"
    m = objects[int(moved.argmax())]
    if m not in blocks or before[m]:
        return "wrong_block"
    where = _where(b[m], b, bowls, others)
    return "positions_off" if where == "success" else where  # in: another block left its bowl


def action_outcome(kinds, colours, start: np.ndarray, action: np.ndarray, text: str) -> str:
    """The ``action`` judgement (module doc) of a 6-D pick + place from slots ``start``."""
    blocks, bowls, others = _targets(kinds, colours, text)
    if not blocks or not bowls:
        return "no_target"
    a = positions(start)
    before = _inside(a, blocks, bowls)
    objects = [i for i, k in enumerate(kinds) if k in ("block", "bowl")]
    gap = np.linalg.norm(a[objects] - np.asarray(action)[:2], axis=1)
    if gap.min() > PICK_EPS:
        return "nothing_moved"
    m = objects[int(gap.argmin())]
    if m not in blocks or before[m]:
        return "wrong_block"
    return _where(np.asarray(action)[3:5], a, bowls, others)


def plan_starts(lat: Latents, episodes: int | None = None) -> list[tuple[int, int]]:
    """(episode, frame) of the first frame of each pick-and-place (where the action row
    changes; the settled last row starts none), as the agent plans from them."""
    if int(lat.spec.get("frame_stride", 1)) != 1 or lat.spec.get("layout") != cliport_state.LAYOUT:
        raise CheckpointError("CLIPort plans are scored on every-frame CLIPort state latents "
                              "(encode-latents --state, no --frame-stride); got "
                              f"layout {lat.spec.get('layout')!r}, stride "
                              f"{lat.spec.get('frame_stride', 1)}")
    n = lat.num_episodes if episodes is None else min(episodes, lat.num_episodes)
    out = []
    for e in range(n):
        acts = lat.actions[lat.episode(e)].numpy()
        change = np.flatnonzero(np.any(acts[1:] != acts[:-1], axis=1)) + 1
        out += [(e, int(t)) for t in np.r_[0, change][:-1]]
    return out


def future_rows(lat: Latents, starts, stride: int, generated: int) -> torch.Tensor:
    """Rows (B, generated + 1) of each start and the frames ``stride``, 2 ``stride``, ... after
    it, clipped to the episode's last (settled) row, as rest frames repeat it."""
    rows = []
    for e, t in starts:
        lo, last = int(lat.offsets[e]), lat.length(e) - 1
        rows.append([lo + min(t + stride * j, last) for j in range(generated + 1)])
    return torch.tensor(rows)


def split(outcomes: list[str]) -> dict[str, Any]:
    """The share of each outcome (``OUTCOMES``, and ``no_target`` where some were), with n."""
    count = Counter(outcomes)
    names = OUTCOMES + (("no_target",) if count["no_target"] else ())
    return {"n": len(outcomes), **{k: round(count[k] / max(len(outcomes), 1), 4) for k in names}}


def captions(variant: str, own: list[str], scenes) -> list[str | None]:
    """Each start's caption of ``variant`` (``CAPTIONS``): its own instruction; the colour words
    swapped; the bowl (block) colour replaced by the first other bowl (block) colour in the
    scene, in slot order (None where the scene has none)."""
    if variant not in CAPTIONS:
        raise ValueError(f"unknown caption variant {variant!r}; valid: {', '.join(CAPTIONS)}")
    out: list[str | None] = []
    for text, (kinds, colours) in zip(own, scenes):
        block, bowl = instruction_colours(text)
        if variant in ("own", "swap"):
            out.append(text if variant == "own" else instruction(bowl, block))
            continue
        kind, keep = ("bowl", bowl) if variant == "bowl" else ("block", block)
        other = next((c for k, c in zip(kinds, colours) if k == kind and c != keep), None)
        out.append(None if other is None else
                   instruction(block, other) if variant == "bowl" else instruction(other, bowl))
    return out


def judge(scenes, start: torch.Tensor, final: torch.Tensor, actions: torch.Tensor | None,
          texts: list[str]) -> dict[str, Any]:
    """The ``plan`` (and, with ``actions``, the ``action``) split of plans from ``start`` to
    ``final`` (B, S, D) under ``texts``."""
    s, f = start.numpy(), final.numpy()
    out = {"plan": split([plan_outcome(*scenes[i], s[i], f[i], t) for i, t in enumerate(texts)])}
    if actions is not None:
        a = actions.numpy()
        out["action"] = split([action_outcome(*scenes[i], s[i], a[i], t)
                               for i, t in enumerate(texts)])
    return out


@torch.no_grad()
def sample_finals(predictor, idm, start: torch.Tensor, generated: int, texts: list[str],
                  guidance_scale: float | None, gen: torch.Generator,
                  batch_size: int = 64) -> tuple[torch.Tensor, torch.Tensor]:
    """The plans' last frames (B, S, D) from ``start`` (B, S, D), and the IDM's pick + place
    on (start, last) (B, A), as ``SlotDiTAgent.plan`` in open loop."""
    finals = []
    for lo in range(0, len(start), batch_size):
        ctx = start[lo:lo + batch_size, None]
        finals.append(predictor.rollout(ctx, generated, texts[lo:lo + batch_size],
                                        guidance_scale, gen)[:, -1])
    final = torch.cat(finals)
    return final, idm(torch.stack([start, final], 1))[:, 0]


def _check(predictor, idm, lat: Latents) -> None:
    """Refuse a predictor, IDM and latents of different slot layouts, or a closed-loop IDM."""
    check_slot_layouts(predictor, idm, lat)
    if predictor.spec.get("layout") != cliport_state.LAYOUT:
        raise CheckpointError(f"eval-plans: the predictor was trained on "
                              f"{predictor.spec.get('layout')!r} latents, not CLIPort state")
    if idm.cfg.frames != 2 or idm.cfg.action_dim != lat.actions.shape[1]:
        raise CheckpointError(f"eval-plans needs an IDM of frame pairs to the latents' "
                              f"{lat.actions.shape[1]}-D pick + place")


@torch.no_grad()
def score_cliport_plans(predictor, idm, lat: Latents, horizon: int = 50, samples: int = 3,
                        guidance_scale: float | None = None, seed: int = 0,
                        episodes: int | None = None,
                        variants: tuple[str, ...] = ("own",)) -> dict[str, Any]:
    """The module doc's splits over ``samples`` plans from each start of the first
    ``episodes`` episodes (None: all), for the true future and for each caption ``variants``
    (``CAPTIONS``: each judged by its own caption, ``follows``, and by the episode's, ``own``);
    ``horizon`` as the agent's (CLIPort's default 50)."""
    if samples < 1 or (episodes is not None and episodes < 1):
        raise ValueError(f"samples and episodes must be >= 1, got {samples}, {episodes}")
    _check(predictor, idm, lat)
    stride = int(predictor.spec.get("frame_stride", 1))
    generated = planned_frames(ControlConfig(mode="open", horizon=horizon, execute=1), stride,
                               idm.pairing["ahead"])
    starts = plan_starts(lat, episodes)
    if not starts:
        raise ValueError("no pick-and-place starts in the latents")
    begin = time.perf_counter()
    true = lat.slots[future_rows(lat, starts, stride, generated)]          # (B, G + 1, S, D)
    start, own = true[:, 0], [lat.instructions[e] for e, _ in starts]
    scenes = [scene(f) for f in start.numpy()]
    out: dict[str, Any] = {
        "starts": len(starts), "episodes": len({e for e, _ in starts}), "samples": samples,
        "horizon": horizon, "generated": generated, "frame_stride": stride,
        "idm_ahead": idm.pairing["ahead"],
        "true": judge(scenes, start, true[:, -1], idm(true[:, [0, -1]])[:, 0], own),
        "static": judge(scenes, start, start, None, own)}
    gen = torch.Generator().manual_seed(seed)
    for variant in variants:
        texts = captions(variant, own, scenes)
        keep = [i for i, t in enumerate(texts) if t is not None]
        if not keep:
            continue
        sub = [texts[i] for i in keep] * samples
        s = start[keep].repeat(samples, 1, 1)
        final, acts = sample_finals(predictor, idm, s, generated, sub, guidance_scale, gen)
        sc = [scenes[i] for i in keep] * samples
        out[variant] = {"follows": judge(sc, s, final, acts, sub),
                        **({} if variant == "own" else
                           {"own": judge(sc, s, final, acts, [own[i] for i in keep] * samples)}),
                        "colour_drift": round(float((final[..., 6:] - s[..., 6:]).abs()
                                                    .amax(-1).mean()), 4)}
    out["seconds"] = round(time.perf_counter() - begin, 1)
    return out


@torch.no_grad()
def caption_errors(predictor, idm, lat: Latents, horizon: int = 50,
                   variants: tuple[str, ...] = CAPTIONS, seed: int = 0,
                   episodes: int | None = None,
                   levels: tuple[int, ...] = (200, 400, 600, 800)) -> dict[str, Any]:
    """The DiT's text evidence on true futures: its v-MSE (the training loss, unweighted) on the
    window of each start (the start observed, the next ``window - 1`` planned frames noised at
    each of ``levels``, one noise draw shared by every caption), under each caption variant and
    under the null caption; ``own_lower``: the share of starts where the episode's own caption
    has the lower error than the variant's (0.5: the DiT does not tell them apart)."""
    stride = int(predictor.spec.get("frame_stride", 1))
    generated = planned_frames(ControlConfig(mode="open", horizon=horizon, execute=1), stride,
                               idm.pairing["ahead"])
    window = predictor.diffusion.cfg.window
    starts = plan_starts(lat, episodes)
    true = lat.slots[future_rows(lat, starts, stride, max(generated, window - 1))][:, :window]
    own = [lat.instructions[e] for e, _ in starts]
    scenes = [scene(f) for f in true[:, 0].numpy()]
    texts = {v: captions(v, own, scenes) for v in dict.fromkeys(("own",) + tuple(variants))}
    x0 = predictor.norm.encode(true.to(predictor.device))
    diffusion, dev = predictor.diffusion, predictor.device
    new = (torch.arange(window) > 0).expand(len(starts), -1).to(dev)
    err = {v: torch.zeros(len(starts)) for v in (*texts, "null")}
    gen = torch.Generator().manual_seed(seed)
    for level in levels:
        k = torch.where(new, level, -1)
        noise = torch.randn(x0.shape, generator=gen).to(x0)
        xk = torch.where(new[..., None, None], diffusion.q_sample(x0, k, noise), x0)
        target = diffusion.v_target(x0, k, noise)
        for v, words in (*texts.items(), ("null", own)):
            fill = [w if w is not None else o for w, o in zip(words, own)]
            tok, mask = predictor.text(fill)
            null = torch.full((len(starts),), v == "null", device=dev)
            out = predictor.net(xk, k.clamp(min=0), tok.to(dev), mask.to(dev), null)
            err[v] += ((out - target) ** 2)[:, 1:].mean((1, 2, 3)).cpu() / len(levels)
    result: dict[str, Any] = {"windows": len(starts), "levels": list(levels)}
    for v, e in err.items():
        have = (torch.ones(len(starts), dtype=torch.bool) if v in ("own", "null") else
                torch.tensor([t is not None for t in texts[v]]))
        result[v] = {"n": int(have.sum()), "v_mse": round(float(e[have].mean()), 6)}
        if v != "own":
            result[v]["own_lower"] = round(float((err["own"] < e)[have].float().mean()), 4)
    return result
