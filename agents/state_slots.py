"""Privileged state slots: the oracle's object states arranged as one slot per object, so the
same DiT and IDM can be trained on ground-truth object-centric latents.

LanguageTable: ``[x, y, cos yaw, sin yaw, one-hot name]`` for each object on the table and
``[x, y, 0, 0, one-hot 'effector']`` for the end effector, positions centred on the workspace
and scaled to about unit range. CLIPort: ``agents.cliport_state``'s layout (kind and colour,
ordered by initial position). ``state_slots`` picks the layout by the dataset's task family.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from agents import cliport_state
from agents.checkpoint import task_family
from agents.latents import Latents, episode_rows
from sandbox.dataset.reader import SandboxDataset

# Workspace centre and half-extent of the LanguageTable board (metres) for state slots.
STATE_CENTRE = (0.375, 0.0)
STATE_SCALE = (0.15, 0.3)


def state_slot_names(data: SandboxDataset) -> list[str]:
    names = sorted({n for e in range(data.num_episodes) for n in data.objects(e)})
    return names + ["effector"]


def state_frame_slots(positions: np.ndarray, yaws: np.ndarray, objects: list[str],
                      effector: np.ndarray, names: list[str], num_slots: int) -> np.ndarray:
    """One frame's state slots (num_slots, 4 + len(names)); unused slots are zero."""
    d = 4 + len(names)
    out = np.zeros((num_slots, d), np.float32)
    cx, cy = STATE_CENTRE
    sx, sy = STATE_SCALE
    for i, name in enumerate(objects):
        out[i, :4] = [(positions[i, 0] - cx) / sx, (positions[i, 1] - cy) / sy,
                      np.cos(yaws[i]), np.sin(yaws[i])]
        out[i, 4 + names.index(name)] = 1.0
    j = len(objects)
    out[j, :2] = [(effector[0] - cx) / sx, (effector[1] - cy) / sy]
    out[j, 4 + names.index("effector")] = 1.0
    return out


def state_slots(root: str | Path, max_episodes: int | None = None,
                names: list[str] | None = None, progress: bool = True,
                num_slots: int | None = None) -> Latents:
    """State slots of a dataset: LanguageTable's named-object layout (``names``: the one-hot
    order), or for a CLIPort dataset ``agents.cliport_state``'s (``num_slots``)."""
    data = SandboxDataset(root)
    if data.num_episodes and task_family(str(data.meta(0).get("task", ""))) == "cliport":
        return cliport_state.state_slots(root, max_episodes, num_slots, progress)
    n = data.num_episodes if max_episodes is None else min(max_episodes, data.num_episodes)
    names = names or state_slot_names(data)
    unknown = sorted({o for e in range(n) for o in data.objects(e)} - set(names))
    if unknown:
        raise ValueError(f"objects {unknown} are not among the state-slot names {names}")
    num_slots = max(len(data.objects(e)) for e in range(n)) + 1
    slots, actions, effector, instr = [], [], [], []
    for e in tqdm(range(n), desc="state slots", unit="ep", disable=not progress):
        states = data.object_states(e)                       # (T, n, 4): x, y, z, yaw
        a, s = episode_rows(data, e)
        objects = data.objects(e)
        frames = [state_frame_slots(states[t, :, :2], states[t, :, 3], objects, s[t], names,
                                    num_slots) for t in range(len(states))]
        slots.append(torch.from_numpy(np.stack(frames)))
        actions.append(torch.from_numpy(a))
        effector.append(torch.from_numpy(s))
        instr.append(data.instruction(e))
    spec = {"representation": "state", "source": str(root), "names": names,
            "num_slots": num_slots, "slot_dim": 4 + len(names),
            "method": "privileged object states, one slot per object"}
    return Latents.from_episodes(slots, actions, effector, instr, spec)
