"""Test-time options of the SlotDiT agent that are not in the paper and did not lift the image
agent past its best on Block-4 b2b (the measurements are in docs/block4-b2b-control.md: several
candidates picked by their medoid 11/100 or by the DiT's text evidence 31/100, fixed noise
3/28, against 35/100 for the plain agent on the same episodes). They stay runnable for whoever
wants to try them on another task or checkpoint: giving any of them as an agent option
(``--agent-option candidates=4``) runs ``ExperimentalSlotDiTAgent`` instead of the paper's loop.

- ``candidates`` N > 1: each re-plan samples N plans in one batch and acts on the one ``select``
  picks: ``medoid``, whose actions are nearest (summed L2) to the other plans', or ``text``,
  the plan the instruction explains best by the DiT's own denoising errors with the instruction
  and with the null caption (``Predictor.text_evidence``, a diffusion classifier).
- ``track`` 1: the plan is still sampled every ``execute`` steps, but each action after its
  first comes from the IDM on (the newest observed slots, the plan's slots for the next step).
- ``smooth`` W > 1: the plan's actions are replaced by their centred moving average over W
  steps (shorter at the plan's ends) before the first ``execute`` are taken.
- ``ensemble`` K > 1 (temporal ensembling, as in ACT): each action is the weighted mean of what
  the newest K plans planned for that step, a plan begun k steps before weighted
  ``exp(-ensemble_decay * k)``; plans overlap where ``execute`` is less than ``horizon``.
- ``plan_noise="fixed"``: every plan of an episode starts from the same noise (the generator
  re-seeded with the agent's seed before each plan), so DDIM with eta 0 is a fixed function of
  the observation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields

import numpy as np
import torch

from agents.control.agent import ControlConfig, SlotDiTAgent, plan_actions

PLAN_NOISE = ("fresh", "fixed")
SELECT = ("medoid", "text")


@dataclass(frozen=True)
class ExperimentalConfig(ControlConfig):
    candidates: int = 1               # plans sampled per re-plan; the one ``select`` picks acts
    select: str = "medoid"            # which candidate: "medoid" or "text" (the text's best)
    track: int = 0                    # 1: each action from (observed slots, the plan's next)
    smooth: int = 1                   # odd W: the plan's actions averaged over W steps
    ensemble: int = 1                 # K: each action averaged over the newest K plans' for it
    ensemble_decay: float = 0.0       # a plan k steps old weighs exp(-decay k) in the average
    plan_noise: str = "fresh"         # "fresh": new noise each plan; "fixed": the same each plan

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.track not in (0, 1):
            raise ValueError(f"track must be 0 or 1, got {self.track}")
        if self.candidates < 1:
            raise ValueError(f"candidates must be at least 1 plan, got {self.candidates}")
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

    @property
    def experimental(self) -> bool:
        """Whether any option of this class differs from its default (off)."""
        return any(getattr(self, f.name) != f.default for f in EXPERIMENTAL_FIELDS)


EXPERIMENTAL_FIELDS = tuple(f for f in fields(ExperimentalConfig)
                            if f.name not in {g.name for g in fields(ControlConfig)})


class ExperimentalSlotDiTAgent(SlotDiTAgent):
    """The SlotDiT agent with the options above (``cfg`` an ``ExperimentalConfig``)."""

    cfg: ExperimentalConfig

    def reset(self, obs, info) -> None:
        super().reset(obs, info)
        self.plan_actions: list[np.ndarray] = []     # each plan's actions (H, A), unclipped

    def act(self, obs) -> np.ndarray:
        action = super().act(obs)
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

    @torch.no_grad()
    def plan(self, context: torch.Tensor) -> list[np.ndarray]:
        start = time.perf_counter()
        if self.cfg.plan_noise == "fixed":
            self.generator.manual_seed(self.seed)
        n = self.cfg.candidates
        contexts = context[None].expand(n, *context.shape)
        futures = self.predictor.rollout(contexts, self.generated, [self._instruction] * n,
                                         self.cfg.guidance_scale, self.generator)  # (N, H, S, D)
        self.stage_timings.add("sample", start)
        start = time.perf_counter()
        current = context[-1]
        if self.cfg.mode == "open":
            pairs = torch.stack([current.expand_as(futures[:, -1]), futures[:, -1]], 1)
            actions = whole = self.idm(pairs)                            # (N, 1, A)
        else:
            whole = moving_average(plan_actions(self.idm, current, futures),
                                   self.cfg.smooth)                      # (N, H, A)
            actions = whole[:, : self.cfg.execute]
        self.stage_timings.add("idm", start)
        start = time.perf_counter()
        best = int(pick_candidates(self.predictor, self.cfg.select, contexts, futures,
                                   actions[None], [self._instruction] * n, self.generator)[0])
        if self.cfg.select == "text" and n > 1:          # the text evidence: more DiT calls
            self.stage_timings.add("sample", start)
        self.plans.append(futures[best])
        self.plan_starts.append(len(self.slot_history) - 1)
        self.plan_actions.append(whole[best].double().numpy())
        return [a.astype(np.float32) for a in self._clip(actions[best].double().numpy())]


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
