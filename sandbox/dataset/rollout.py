"""Roll out one seeded episode of an agent and capture it as an ``EpisodeRecord``.

Frames come from the env's recording (the frame after reset, every frame a long motion
requests, the frame after each step), each with its object masks and the task's observation.
Row actions follow LeRobot: a frame taken inside step k carries step k's action; a frame taken
after reset or after step k carries the action that follows it (k + 1); the last frame carries
zeros and ``done``.

With a ``prefix`` agent the episode starts elsewhere: that agent acts for ``prefix_steps``
unrecorded steps from the reset, then ``agent`` takes over, and the record begins with the
handover frame (DART/DAgger-style coverage of states the oracle itself never visits).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sandbox.dataset.record import EpisodeRecord
from sandbox.episode import instruction_text


def _state_vector(obs: dict[str, Any]) -> np.ndarray:
    return np.asarray(obs["effector_translation"], dtype=np.float32).reshape(-1)


def rollout(env, agent, seed: int, max_steps: int, prefix=None,
            prefix_steps: int = 0) -> EpisodeRecord | None:
    """One episode of ``agent`` on ``env`` (built with ``render_mode="rgb_array"``); None when
    the ``prefix`` agent's steps already end the episode (nothing is left to record)."""
    base = env.unwrapped
    base.record_frames = base.record_extras = prefix is None
    obs, info = env.reset(seed=seed)
    instruction = instruction_text(obs.get("instruction", ""))
    if prefix is not None:
        prefix.reset(obs, info)
        for _ in range(prefix_steps):
            action = np.asarray(prefix.act(obs), dtype=np.float32).reshape(-1)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                return None
        base.record_frames = base.record_extras = True
        base.record_current_frame()
    agent.reset(obs, info)
    frames = base.take_frames()
    extras = base.take_extras()
    step_of = [0] * len(frames)          # which step each frame belongs to (0 = before any)
    actions: list[np.ndarray] = []
    terminated = truncated = False
    steps = 0
    while not (terminated or truncated) and steps < max_steps:
        action = np.asarray(agent.act(obs), dtype=np.float32).reshape(-1)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        actions.append(action)
        new_frames, new_extras = base.take_frames(), base.take_extras()
        frames += new_frames
        extras += new_extras
        step_of += [steps] * len(new_frames)
    objects = extras[0]["objects"]
    n_action = len(actions[0]) if actions else int(np.prod(env.action_space.shape))
    zeros = np.zeros(n_action, dtype=np.float32)
    rows_action, rows_primitive = [], []
    for k, extra in zip(step_of, extras):
        # Inside step k: its action. After reset / step k: the next action (zeros at the end).
        nxt = k if extra["during_step"] else k + 1
        rows_action.append(actions[nxt - 1] if 1 <= nxt <= len(actions) else zeros)
        rows_primitive.append(max(nxt - 1, 0) if nxt <= len(actions) else len(actions))
    states = np.zeros((len(frames), len(objects), 4), dtype=np.float32)
    for t, extra in enumerate(extras):
        privileged = extra["obs"]["state"]
        for i, name in enumerate(objects):
            s = privileged[name]
            states[t, i, :3] = s["position"]
            states[t, i, 3] = float(s["yaw"])
    last_state = extras[0]["obs"]["state"]
    static_keys = [k for k in next(iter(last_state.values())) if k not in ("position", "yaw")]
    object_info = {n: {k: str(last_state[n][k]) for k in static_keys} for n in objects}
    done = np.zeros(len(frames), dtype=bool)
    done[-1] = True
    return EpisodeRecord(
        seed=int(seed), instruction=instruction, frames=np.stack(frames).astype(np.uint8),
        state=np.stack([_state_vector(e["obs"]) for e in extras]),
        action=np.stack(rows_action).astype(np.float32),
        masks=np.stack([e["labels"] for e in extras]).astype(np.uint8),
        objects=list(objects), object_states=states, object_info=object_info, done=done,
        primitive_index=np.asarray(rows_primitive, dtype=np.int64),
        success=bool(info.get("success", False)),
        meta={"steps": steps, "prefix_steps": prefix_steps if prefix is not None else 0,
              "task": info.get("task"), **{k: v for k, v in info.items()
              if isinstance(v, (str, int, float, bool)) and k not in ("success", "is_success")}},
    )
