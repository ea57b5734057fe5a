"""The SlotDiT agent, as the paper's appendix runs it: slots of the current observation ->
SlotDiT's future slots -> the IDM's actions, executed by the env (LanguageTable's action is an
end-effector delta that the sandbox's mink IK turns into joint targets; CLIPort's a pick and a
place pose).

Closed loop (LanguageTable): encode the newest observation, generate ``horizon`` (9) future
slot sets from it, turn each consecutive pair (current, f1), (f1, f2), ... into an effector
delta with the IDM, apply the first ``execute`` of them (all 9 by default, as in the paper),
then re-encode and plan again, until the env reports success or the step limit. Every
observation is encoded, also between plans, so a slot model with a transition keeps its state.
The image-slot agent encodes each frame afresh by default (``encode``; see
``agents.control.factories``).

Open loop (CLIPort): generate the future slot sets of the next ``horizon`` frames (50; the
paper's 70 is its videos' length of one pick-and-place) from the current frame, and the IDM
maps (current, last) to one pick-and-place action; each env step (a pick-and-place) plans again
from its result. A predictor trained on every k-th frame (``frame_stride`` in its latents)
generates ceil(horizon / k) sets to cover them.

Options that are not in the paper and did not lift the image agent past its best (several
candidate plans, tracking, smoothing, temporal ensembling, fixed noise) are in
``agents.control.experimental``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from agents.control.observers import ImageObserver, Observer, ReadoutObserver, check_encoding
from agents.control.video import mask_panels, side_by_side
from agents.device import resolve
from agents.slotdit.diffusion import SCHEDULES
from sandbox.agent import Agent
from sandbox.episode import instruction_text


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
        if self.schedule is not None and self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {', '.join(SCHEDULES)}, got "
                             f"{self.schedule!r}")
        if self.encode is not None:
            check_encoding(self.encode)
        resolve(self.device, "the agent option device")


def agent_settings(cfg: ControlConfig, observer: Observer, predictor=None) -> dict[str, Any]:
    """The options an agent really runs with, for the run's record: ``cfg`` with ``encode``
    resolved to how its observer encodes image slots (None for state slots) and, where it
    samples plans from ``predictor``, the sampler's settings that ``cfg`` leaves to it."""
    out = {**asdict(cfg), "encode": observer.encoding}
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
        self.generated = planned_frames(cfg, int(predictor.spec.get("frame_stride", 1)),
                                        idm.pairing["ahead"])
        self.seed = int(seed)
        self.generator = torch.Generator()
        self.stage_timings = Timings()
        self.slot_history: list[torch.Tensor] = []   # observed slots, one per observation
        self.plans: list[torch.Tensor] = []          # generated future slots, one per plan
        self.plan_starts: list[int] = []             # the observation index each plan began at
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
        return self._queue.pop(0)

    # -- planning ----------------------------------------------------------------------------
    @torch.no_grad()
    def plan(self, context: torch.Tensor) -> list[np.ndarray]:
        """Actions from the latest observed slots (C, S, D), the newest last: the first
        ``execute`` (closed loop) or the single pick-and-place (open loop)."""
        start = time.perf_counter()
        future = self.predictor.rollout(context[None], self.generated, [self._instruction],
                                        self.cfg.guidance_scale, self.generator)[0]  # (H, S, D)
        self.stage_timings.add("sample", start)
        start = time.perf_counter()
        current = context[-1]
        if self.cfg.mode == "open":
            actions = self.idm(torch.stack([current, future[-1]])[None])[0]          # (1, A)
        else:
            actions = plan_actions(self.idm, current, future[None])[0][: self.cfg.execute]
        self.stage_timings.add("idm", start)
        self.plans.append(future)
        self.plan_starts.append(len(self.slot_history) - 1)
        return [a.astype(np.float32) for a in self._clip(actions.double().numpy())]

    def _clip(self, actions: np.ndarray) -> np.ndarray:
        return clip_deltas(actions, self.action_space, self.cfg.mode)

    # -- pictures ----------------------------------------------------------------------------
    def video_frames(self, frames: list[np.ndarray]) -> list[np.ndarray]:
        """The episode's frames with the observed and the predicted slot masks beside them
        (image slots only; state-slot agents return the frames unchanged)."""
        return slot_video(self.observer, frames, self.slot_history, self.plans, self.plan_starts)


def planned_frames(cfg: ControlConfig, stride: int, ahead: int | None) -> int:
    """How many slot sets a plan generates: a predictor trained on every ``stride``-th frame
    generates ceil(horizon / stride); refuses a closed loop on strided frames (one action per
    frame) and an open loop whose plan does not reach as far as the IDM's pairs (``ahead``)."""
    if stride != 1 and cfg.mode == "closed":
        raise ValueError(f"closed-loop control applies one action per frame; the predictor "
                         f"was trained on every {stride}th frame")
    generated = -(-cfg.horizon // stride)
    if cfg.mode == "open" and ahead is not None and ahead != generated * stride:
        raise ValueError(f"the IDM reads frames {ahead} apart; this plan's last frame is "
                         f"{generated * stride} ahead ({generated} generated every "
                         f"{stride}th frame for horizon {cfg.horizon}); set horizon so that "
                         f"they agree")
    return generated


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
    if mode == "closed":
        return np.clip(actions, action_space.low, action_space.high)
    return actions


def slot_video(observer: Observer, frames, observed, plans, starts) -> list[np.ndarray]:
    """Frames | observed slot masks | predicted slot masks. A readout agent plans in states:
    its frames get the masks of the image slots it read and no predicted panel."""
    if isinstance(observer, ReadoutObserver):
        observer, observed, plans = observer.image, observer.image_history, None
    if not isinstance(observer, ImageObserver) or not frames or not observed:
        return frames
    model = observer.model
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
