"""The SlotDiT agent: slots of the current observation -> SlotDiT's future slots -> the IDM's
actions, executed by the env (LanguageTable's action is an end-effector delta that the
sandbox's mink IK turns into joint targets; CLIPort's a pick and a place pose).

Closed loop (LanguageTable): encode the newest observation, generate ``horizon`` (9) future
slot sets from it, turn each consecutive pair (current, f1), (f1, f2), ... into an effector
delta with the IDM, apply the first ``execute`` of them (all 9 by default, as in the paper),
then re-encode and plan again, until the env reports success or the step limit. With
``candidates`` N > 1 each re-plan samples N plans in one batch and acts on the medoid: the plan
whose actions are nearest (summed L2) to the other plans' (not in the paper); with
``select="text"`` on the plan the instruction explains best, by the DiT's own denoising errors
with the instruction and with the null caption (``Predictor.text_evidence``, a diffusion
classifier; not in the paper). With ``track``
the plan is still sampled every ``execute`` steps, but each action after its first comes from
the IDM on (the newest observed slots, the plan's slots for the next step), so the plan is
tracked from where the scene really is (not in the paper). With ``smooth`` W > 1 the plan's
``horizon`` actions are replaced by their centred moving average over W steps (shorter at the
plan's ends) before the first ``execute`` are taken: the IDM reads each step from two noisy
predicted slot sets, and averaging neighbouring steps trades that noise for a shorter, rounder
path (not in the paper). With ``ensemble`` K > 1 (temporal ensembling, as in ACT) each action
is the weighted mean of what the newest K plans planned for that step, a plan that began k steps
before it weighted ``exp(-ensemble_decay * k)`` (0: equally); plans overlap where ``execute`` is
less than ``horizon``, so each step's action averages plans made from different observations
(not in the paper). With ``plan_noise="fixed"`` every plan of an episode starts from the same
noise (the generator re-seeded with the agent's seed before each plan); DDIM with eta 0 is then a
fixed function of the observation, so nearby observations give nearby plans, where by default
(``"fresh"``) each plan draws new noise and may take another of the plans the DiT allows (not
in the paper). Every
observation is encoded, also between plans, so the slot model's transition keeps its state;
with ``encode="fresh"`` each frame is encoded from the initial slots instead, with
``encode="window"`` the newest ``encode_window`` frames as one clip (neither in the paper; see
``ImageObserver``). The image-slot agent encodes afresh by default and ``gt-slots`` as its
IDM's latents were (``agents.control.factories``).

Open loop (CLIPort): generate the future slot sets of the next ``horizon`` frames (50; the
paper's 70 is its videos' length of one pick-and-place) from the current frame, and the IDM
maps (current, last) to one pick-and-place action; each env step (a pick-and-place) plans again
from its result. A predictor trained on every k-th frame (``frame_stride`` in its latents)
generates ceil(horizon / k) sets to cover them.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from agents.control.observers import Observer, check_encoding
from agents.control.video import mask_panels, side_by_side
from agents.device import resolve
from agents.slotdit.diffusion import SCHEDULES
from sandbox.agent import Agent
from sandbox.episode import instruction_text

PLAN_NOISE = ("fresh", "fixed")
SELECT = ("medoid", "text")


@dataclass(frozen=True)
class ControlConfig:
    mode: str = "closed"              # "closed" (LanguageTable) or "open" (CLIPort)
    horizon: int = 9                  # future slot sets generated per plan
    execute: int = 9                  # actions applied before re-planning (closed loop)
    context: int = 1                  # observed frames given as context (the paper: 1)
    sampling_steps: int | None = None  # DDIM steps (None: the checkpoint's, 50)
    guidance_scale: float | None = None  # None: the checkpoint's (1.5)
    guidance: str | None = None       # what guidance drops: None, the checkpoint's ("history+text")
    schedule: str | None = None       # "full" or "pyramid" (agents.slotdit.diffusion); None: "full"
    candidates: int = 1               # plans sampled per re-plan; the medoid's actions are used
    select: str = "medoid"            # which candidate: "medoid" or "text" (the text's best)
    track: int = 0                    # 1: each action from (observed slots, the plan's next)
    smooth: int = 1                   # odd W: the plan's actions averaged over W steps
    ensemble: int = 1                 # K: each action averaged over the newest K plans' for it
    ensemble_decay: float = 0.0       # a plan k steps old weighs exp(-decay k) in the average
    plan_noise: str = "fresh"         # "fresh": new noise each plan; "fixed": the same each plan
    encode: str | None = None         # image slots: recurrent, fresh or window; None: the agent's
    encode_window: int = 4            # frames of a "window" encoding's clip
    device: str = "cpu"               # where SlotDiT samples (agents.device); the rest: CPU

    def __post_init__(self) -> None:
        if self.mode not in ("closed", "open"):
            raise ValueError(f"mode must be 'closed' or 'open', got {self.mode!r}")
        if self.horizon < 1 or not 1 <= self.execute <= self.horizon:
            raise ValueError(f"need horizon >= 1 and 1 <= execute <= horizon, got horizon="
                             f"{self.horizon}, execute={self.execute}")
        if self.context < 1:
            raise ValueError(f"context must be at least 1 frame, got {self.context}")
        if self.track not in (0, 1):
            raise ValueError(f"track must be 0 or 1, got {self.track}")
        if self.candidates < 1:
            raise ValueError(f"candidates must be at least 1 plan, got {self.candidates}")
        if self.schedule is not None and self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {', '.join(SCHEDULES)}, got "
                             f"{self.schedule!r}")
        if self.encode is not None:
            check_encoding(self.encode)
        if self.smooth < 1 or self.smooth % 2 == 0:
            raise ValueError(f"smooth must be an odd number of steps (1: off), got {self.smooth}")
        if self.select not in SELECT:
            raise ValueError(f"select must be one of {', '.join(SELECT)}, got {self.select!r}")
        if self.plan_noise not in PLAN_NOISE:
            raise ValueError(f"plan_noise must be one of {', '.join(PLAN_NOISE)}, got "
                             f"{self.plan_noise!r}")
        if self.ensemble < 1:
            raise ValueError(f"ensemble must be at least 1 plan (1: off), got {self.ensemble}")
        if self.ensemble_decay < 0:
            raise ValueError(f"ensemble_decay must be >= 0, got {self.ensemble_decay}")
        if self.ensemble > 1 and (self.mode != "closed" or self.track):
            raise ValueError("ensemble averages closed-loop plans' actions; it needs "
                             "mode='closed' and track=0")
        resolve(self.device, "the agent option device")


def agent_settings(cfg: ControlConfig, observer, predictor=None) -> dict[str, Any]:
    """The options an agent really runs with, for the run's record: ``cfg`` with ``encode``
    resolved to how its observer encodes image slots (None for state slots) and, where it
    samples plans from ``predictor``, the sampler's settings that ``cfg`` leaves to it."""
    image = getattr(observer, "image", observer)          # a readout observer's image slots
    out = {**asdict(cfg), "encode": getattr(image, "encode", None)}
    if predictor is not None:                 # loaded with cfg's steps and guidance, if any
        d = predictor.diffusion.cfg
        out.update(sampling_steps=d.sampling_steps, guidance=d.guidance, schedule=d.schedule,
                   guidance_scale=d.guidance_scale if cfg.guidance_scale is None
                   else cfg.guidance_scale)
    return out


class Timings:
    """Wall seconds per stage of the agent (encode, sample, idm), summed over calls."""

    def __init__(self, stages: tuple[str, ...] = ("encode", "sample", "idm")) -> None:
        self.seconds = {s: 0.0 for s in stages}
        self.calls = {s: 0 for s in stages}

    def add(self, stage: str, start: float) -> None:
        self.seconds[stage] += time.perf_counter() - start
        self.calls[stage] += 1


class SlotDiTAgent(Agent):
    """Plans in slot space with a ``Predictor`` and acts through an ``InverseDynamics``."""

    def __init__(self, observer: Observer, predictor, idm, action_space, seed: int,
                 cfg: ControlConfig = ControlConfig()) -> None:
        self.observer, self.predictor, self.idm = observer, predictor, idm.eval()
        self.action_space, self.cfg = action_space, cfg
        # a predictor trained on every k-th frame generates ceil(horizon / k) frames
        stride = int(getattr(predictor, "spec", {}).get("frame_stride", 1))
        if stride != 1 and cfg.mode == "closed":
            raise ValueError(f"closed-loop control applies one action per frame; the predictor "
                             f"was trained on every {stride}th frame")
        self.generated = -(-cfg.horizon // stride)
        # an IDM of (first, ``ahead`` frames later) pairs reads plans that reach that far
        ahead = idm.pairing["ahead"]
        if cfg.mode == "open" and ahead is not None and ahead != self.generated * stride:
            raise ValueError(f"the IDM reads frames {ahead} apart; this plan's last frame is "
                             f"{self.generated * stride} ahead ({self.generated} generated every "
                             f"{stride}th frame for horizon {cfg.horizon}); set horizon so that "
                             f"they agree")
        self.seed = int(seed)
        self.generator = torch.Generator()
        self.stage_timings = Timings()
        self.slot_history: list[torch.Tensor] = []   # observed slots, one per observation
        self.plans: list[torch.Tensor] = []          # generated future slots, one per plan
        self.plan_starts: list[int] = []             # the observation index each plan began at
        self.plan_actions: list[np.ndarray] = []     # each plan's actions (H, A), unclipped
        self._queue: list[np.ndarray] = []
        self._instruction = ""
        self._observed_first = False

    def settings(self) -> dict[str, Any]:
        return agent_settings(self.cfg, self.observer, self.predictor)

    def timings(self) -> dict[str, float]:
        return self.stage_timings.seconds

    # -- Agent protocol ----------------------------------------------------------------------
    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        self.generator.manual_seed(self.seed)
        self._instruction = instruction_text(obs.get("instruction", info.get("instruction")))
        self.slot_history, self.plans, self.plan_starts, self._queue = [], [], [], []
        self.plan_actions = []
        start = time.perf_counter()
        self.slot_history.append(self.observer.reset(obs, info))
        self.stage_timings.add("encode", start)
        self._observed_first = True

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        if not self._observed_first:
            start = time.perf_counter()
            self.slot_history.append(self.observer.observe(obs))
            self.stage_timings.add("encode", start)
        self._observed_first = False
        if not self._queue:
            self._queue = self.plan(torch.stack(self.slot_history[-self.cfg.context:]))
        action = self._queue.pop(0)
        k = len(self.slot_history) - 1 - self.plan_starts[-1]    # steps since the plan began
        if self.cfg.track and self.cfg.mode == "closed" and k > 0:
            action = self.track_action(self.slot_history[-1], self.plans[-1][k])
        elif self.cfg.ensemble > 1:
            action = self.ensembled_action(len(self.slot_history) - 1)
        return action

    def ensembled_action(self, step: int) -> np.ndarray:
        """The weighted mean of the actions that the newest ``ensemble`` plans planned for
        observation index ``step`` (those whose horizon reaches it), clipped."""
        total, weight = 0.0, 0.0
        for start, actions in zip(self.plan_starts[-self.cfg.ensemble:],
                                  self.plan_actions[-self.cfg.ensemble:]):
            k = step - start
            if 0 <= k < len(actions):
                w = float(np.exp(-self.cfg.ensemble_decay * k))
                total, weight = total + w * actions[k], weight + w
        return self._clip(total / weight).astype(np.float32)

    @torch.no_grad()
    def track_action(self, observed: torch.Tensor, planned: torch.Tensor) -> np.ndarray:
        """The IDM's action from the observed slots (S, D) to the planned next ones (S, D)."""
        start = time.perf_counter()
        action = self.idm(torch.stack([observed, planned])[None])[0, 0].double().numpy()
        self.stage_timings.add("idm", start)
        return self._clip(action).astype(np.float32)

    def _clip(self, actions: np.ndarray) -> np.ndarray:
        return clip_deltas(actions, self.action_space, self.cfg.mode)

    # -- planning ----------------------------------------------------------------------------
    @torch.no_grad()
    def plan(self, context: torch.Tensor) -> list[np.ndarray]:
        """Actions from the latest observed slots (C, S, D), the newest last: the first
        ``execute`` (closed loop) or the single pick-and-place (open loop)."""
        start = time.perf_counter()
        if self.cfg.plan_noise == "fixed":
            self.generator.manual_seed(self.seed)
        n = self.cfg.candidates
        current = context[-1]
        futures = self.predictor.rollout(context[None].expand(n, *context.shape),
                                         self.generated, [self._instruction] * n,
                                         self.cfg.guidance_scale, self.generator)  # (N, H, S, D)
        self.stage_timings.add("sample", start)
        start = time.perf_counter()
        if self.cfg.mode == "open":
            pairs = torch.stack([current.expand_as(futures[:, -1]), futures[:, -1]], 1)
            actions = self.idm(pairs)                                    # (N, 1, A)
        else:
            whole = moving_average(plan_actions(self.idm, current, futures),
                                   self.cfg.smooth)                      # (N, H, A)
            actions = whole[:, : self.cfg.execute]
        self.stage_timings.add("idm", start)
        start = time.perf_counter()
        best = int(pick_candidates(self.predictor, self.cfg.select,
                                   context[None].expand(n, *context.shape), futures,
                                   actions[None], [self._instruction] * n, self.generator)[0])
        if self.cfg.select == "text" and n > 1:          # the text evidence: more DiT calls
            self.stage_timings.add("sample", start)
        self.plans.append(futures[best])
        self.plan_starts.append(len(self.slot_history) - 1)
        if self.cfg.mode == "closed":
            self.plan_actions.append(whole[best].double().numpy())
        return [a.astype(np.float32) for a in self._clip(actions[best].double().numpy())]

    # -- pictures ----------------------------------------------------------------------------
    def video_frames(self, frames: list[np.ndarray]) -> list[np.ndarray]:
        """The episode's frames with the observed and the predicted slot masks beside them
        (image slots only; state-slot agents return the frames unchanged)."""
        return slot_video(self.observer, frames, self.slot_history, self.plans, self.plan_starts)


def plan_actions(idm, current: torch.Tensor, futures: torch.Tensor) -> torch.Tensor:
    """The IDM's actions along plans: current slots (S, D) or (N, S, D) and planned slots
    (N, H, S, D) -> (N, H, A), the first from (current, first planned), then each consecutive
    planned pair."""
    start = current.expand_as(futures[:, 0])[:, None]
    seq = torch.cat([start, futures], 1)                                 # (N, H + 1, S, D)
    pairs = torch.stack([seq[:, :-1], seq[:, 1:]], 2).flatten(0, 1)      # (N H, 2, S, D)
    return idm(pairs)[:, 0].unflatten(0, futures.shape[:2])


def clip_deltas(actions: np.ndarray, action_space, mode: str) -> np.ndarray:
    """Closed-loop effector deltas clipped to the action space; open loop (a pick and a place,
    which the primitive clips to its workspace itself): unchanged."""
    if hasattr(action_space, "low") and mode == "closed":
        return np.clip(actions, action_space.low, action_space.high)
    return actions


def medoid(actions: torch.Tensor) -> int:
    """Index of the candidate (N, K, A) whose actions have the least summed L2 distance to the
    other candidates' (0 for a single candidate)."""
    flat = actions.flatten(1).double()
    return int(torch.cdist(flat, flat).sum(1).argmin())


def pick_candidates(predictor, select: str, context: torch.Tensor, futures: torch.Tensor,
                    actions: torch.Tensor, texts: list[str],
                    generator: torch.Generator | None = None) -> torch.Tensor:
    """For B starts of N candidate plans each, the index (B,) of the one to act on: the
    medoid of its actions (``select="medoid"``) or the plan its instruction explains best
    (``"text"``, ``Predictor.text_evidence``). ``actions`` (B, N, K, A); ``context``
    (B N, C, S, D), ``futures`` (B N, H, S, D) and ``texts`` (B N) run start-major."""
    b, n = actions.shape[:2]
    if n == 1:
        return torch.zeros(b, dtype=torch.long)
    if select == "text":
        return predictor.text_evidence(context, futures, texts, generator).view(b, n).argmax(1)
    return torch.tensor([medoid(a) for a in actions])


def moving_average(actions: torch.Tensor, width: int) -> torch.Tensor:
    """Centred moving average of each plan's actions (N, K, A) over ``width`` (odd) steps; at
    the plan's ends the window is cut to the steps there are. ``width`` 1 returns the input."""
    if width == 1:
        return actions
    half = width // 2
    ones = torch.ones_like(actions[..., :1])
    csum = torch.nn.functional.pad(torch.cat([actions, ones], -1).cumsum(1), (0, 0, 1, 0))
    k = torch.arange(actions.shape[1])
    lo, hi = (k - half).clamp(min=0), (k + half + 1).clamp(max=actions.shape[1])
    window = csum[:, hi] - csum[:, lo]
    return window[..., :-1] / window[..., -1:]


def slot_video(observer, frames, observed, plans, starts) -> list[np.ndarray]:
    """Frames | observed slot masks | predicted slot masks. A readout agent plans in states:
    its frames get the masks of the image slots it read and no predicted panel."""
    if getattr(observer, "image", None) is not None:
        observer, observed, plans = observer.image, observer.image_history, None
    model = getattr(observer, "model", None)
    if model is None or not frames or not observed:
        return frames
    n = min(len(frames), len(observed))
    seen = mask_panels(model, torch.stack(observed[:n]), frames[:n])
    if plans is None:                      # nothing predicted in slot space
        return side_by_side(frames, seen)
    predicted: list[np.ndarray | None] = [None] * len(frames)
    for plan, t0 in zip(plans, starts):
        idx = [t0 + 1 + k for k in range(len(plan)) if t0 + 1 + k < len(frames)]
        if idx:
            for i, p in zip(idx, mask_panels(model, plan[: len(idx)], [frames[i] for i in idx])):
                predicted[i] = p
    return side_by_side(frames, seen, predicted)
