"""The GT-slots agent: the paper's upper bound for the SlotDiT pipeline.

Instead of generating future slots, it looks ahead with the task's scripted oracle: a shadow
env (the same task, reset with the episode's seed, then set to the real env's physics and
controller state) runs the oracle for ``horizon`` steps, and the slots of those true future
observations, continuing from the real observation's slots, go through the same IDM. The real
env then executes the IDM's actions, ``execute`` of them per look-ahead, exactly like the
SlotDiT agent executes its plan. On CLIPort (open loop) the look-ahead is one oracle step, a
whole pick-and-place, and the IDM maps (the current slots, the settled slots after it) to the
action. Everything the agent does to the real env goes through its
actions; the shadow is only read.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from agents.control.observers import Observer, peek
from agents.control.agent import (
    ControlConfig,
    Timings,
    agent_settings,
    clip_deltas,
    slot_video,
)
from sandbox.agent import Agent
from sandbox.env import TabletopEnv


class GTSlotsAgent(Agent):
    def __init__(self, env, observer: Observer, idm, make_oracle, seed: int,
                 cfg: ControlConfig = ControlConfig(), image_size=None) -> None:
        if idm.pairing["pairs"] == "first_ahead":
            raise ValueError("gt-slots reads (current, settled) pairs; this IDM was trained on "
                             f"(first, {idm.pairing['ahead']} frames later) pairs, for "
                             f"SlotDiT's plans: give it a first_last IDM")
        self.env = env.unwrapped
        base = self.env
        # the same perturbations (sandbox.perturb), drawn alike from the episode's seed
        self.shadow = TabletopEnv(base.task.replica(), image_size=image_size,
                                  max_episode_steps=10 ** 6, framing=base.framing,
                                  perturb=getattr(base, "perturb", None))
        self.oracle = make_oracle(self.shadow, seed)
        self.observer, self.idm, self.cfg = observer, idm.eval(), cfg
        self.action_space = env.action_space
        self.stage_timings = Timings(("oracle", "encode", "idm"))
        self.current: torch.Tensor | None = None
        self.slot_history: list[torch.Tensor] = []
        self.plans: list[torch.Tensor] = []
        self.plan_starts: list[int] = []
        self._queue: list[np.ndarray] = []
        self._fresh = False

    def settings(self) -> dict[str, Any]:
        return agent_settings(self.cfg, self.observer)

    def timings(self) -> dict[str, float]:
        return self.stage_timings.seconds

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        seed = self.env.episode_seed
        if seed is None:
            raise RuntimeError("the GT-slots agent needs an env reset with a seed (its shadow "
                               "env replays the episode from it)")
        shadow_obs, shadow_info = self.shadow.reset(seed=seed)
        if shadow_obs["instruction"] != obs["instruction"]:
            raise RuntimeError("the shadow env does not reproduce the episode (instructions "
                               f"differ: {shadow_obs['instruction']!r} vs "
                               f"{obs['instruction']!r})")
        self.oracle.reset(shadow_obs, shadow_info)
        self.current = self.observer.reset(obs, info)
        self.slot_history, self.plans, self.plan_starts = [self.current], [], []
        self._queue, self._fresh = [], True

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        if not self._fresh:
            start = time.perf_counter()
            self.current = self.observer.observe(obs)
            self.slot_history.append(self.current)
            self.stage_timings.add("encode", start)
        self._fresh = False
        if not self._queue:
            self._queue = self.look_ahead()
        return self._queue.pop(0)

    @torch.no_grad()
    def look_ahead(self) -> list[np.ndarray]:
        start = time.perf_counter()
        self.shadow.restore(self.env.snapshot())
        future_obs = []
        obs = self.shadow._observation()
        # open loop (CLIPort): one oracle step is the whole pick-and-place; its settled
        # observation is the last frame the IDM reads
        for _ in range(1 if self.cfg.mode == "open" else self.cfg.horizon):
            obs, _, terminated, _, _ = self.shadow.step(self.oracle.act(obs))
            future_obs.append(obs)
            if terminated:
                break
        self.stage_timings.add("oracle", start)
        start = time.perf_counter()
        future = peek(self.observer, future_obs)
        self.stage_timings.add("encode", start)
        self.plans.append(future)
        self.plan_starts.append(len(self.slot_history) - 1)
        start = time.perf_counter()
        if self.cfg.mode == "open":
            actions = self.idm(torch.stack([self.current, future[-1]])[None])[:, 0]
        else:
            seq = torch.cat([self.current[None], future])
            actions = self.idm(torch.stack([seq[:-1], seq[1:]], 1))[:, 0][: self.cfg.execute]
        out = clip_deltas(actions.double().numpy(), self.action_space, self.cfg.mode)
        self.stage_timings.add("idm", start)
        return [a.astype(np.float32) for a in out]

    def video_frames(self, frames: list[np.ndarray]) -> list[np.ndarray]:
        """Frames with the observed and the looked-ahead slot masks beside them."""
        return slot_video(self.observer, frames, self.slot_history, self.plans, self.plan_starts)

    def close(self) -> None:
        self.shadow.close()
