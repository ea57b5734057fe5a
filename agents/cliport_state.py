"""Privileged state slots for CLIPort put-block-in-bowl.

One slot per object on the table, then the suction tip: ``[x, y, z, block, bowl, effector,
r, g, b]``, positions centred on CLIPort's workspace and scaled to about unit range, the kind
one-hot, and the object's RGB colour (zero for the tip). Unlike LanguageTable's four named
blocks, CLIPort's objects change colour every episode, so a slot names its object by what it
looks like, not by an identity; the colour is what the instruction refers to, and it is given as
RGB so that unseen colours land between the seen ones instead of on an unknown one-hot.

The slot order is the objects' initial position (x, then y), fixed at an episode's first frame.
The dataset lists target bowls and blocks first; keeping that order would tell the predictor
which objects the instruction means without reading it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from tqdm import tqdm

from agents.latents import Latents
from sandbox.dataset.reader import SandboxDataset
from tasks.cliport.colors import COLORS

CENTRE = (0.5, 0.0, 0.0)    # CLIPort's workspace: x in [0.25, 0.75], y in [-0.5, 0.5]
SCALE = (0.25, 0.5, 0.3)
KINDS = ("block", "bowl", "effector")
SLOT_DIM = 3 + len(KINDS) + 3
LAYOUT = "cliport"


def slot_order(initial_xy: np.ndarray) -> np.ndarray:
    """Indices of the objects sorted by their initial (x, y) (``np.lexsort``: x first)."""
    xy = np.round(np.asarray(initial_xy, float).reshape(-1, 2), 6)
    return np.lexsort((xy[:, 1], xy[:, 0]))


def frame_slots(positions: np.ndarray, kinds: Sequence[str], colours: Sequence[str],
                effector: np.ndarray, num_slots: int) -> np.ndarray:
    """One frame's slots (num_slots, SLOT_DIM) for objects already in slot order; unused
    slots are zero."""
    if len(kinds) + 1 > num_slots:
        raise ValueError(f"{len(kinds)} objects and the tip need {len(kinds) + 1} slots, "
                         f"got {num_slots}")
    out = np.zeros((num_slots, SLOT_DIM), np.float32)
    centre, scale = np.array(CENTRE), np.array(SCALE)
    for i, (kind, colour) in enumerate(zip(kinds, colours)):
        if kind not in KINDS[:2]:
            raise ValueError(f"unknown object kind {kind!r}; valid: block, bowl")
        if colour not in COLORS:
            raise ValueError(f"unknown colour {colour!r}; valid: {', '.join(COLORS)}")
        out[i, :3] = (np.asarray(positions[i], float)[:3] - centre) / scale
        out[i, 3 + KINDS.index(kind)] = 1.0
        out[i, 6:] = COLORS[colour]
    j = len(kinds)
    out[j, :3] = (np.asarray(effector, float)[:3] - centre) / scale
    out[j, 3 + KINDS.index("effector")] = 1.0
    return out


def state_slots(root: str | Path, max_episodes: int | None = None,
                num_slots: int | None = None, progress: bool = True):
    """State-slot ``Latents`` of a CLIPort dataset (actions: the 6-D pick + place per row)."""
    data = SandboxDataset(root)
    n = data.num_episodes if max_episodes is None else min(max_episodes, data.num_episodes)
    need = max(len(data.objects(e)) for e in range(n)) + 1
    num_slots = need if num_slots is None else int(num_slots)
    if num_slots < need:
        raise ValueError(f"{root} has episodes with {need - 1} objects; need {need} slots, "
                         f"got {num_slots}")
    slots, actions, effector, instr = [], [], [], []
    for e in tqdm(range(n), desc="state slots", unit="ep", disable=not progress):
        names, info = data.objects(e), data.object_info(e)
        states = data.object_states(e)                        # (T, n, 4): x, y, z, yaw
        order = slot_order(states[0, :, :2])
        kinds = [info[names[i]]["kind"] for i in order]
        colours = [info[names[i]]["color"] for i in order]
        table = data.table(e)
        t_len = data.length(e)
        tip = np.array(table["state"], np.float32).reshape(t_len, -1)
        frames = [frame_slots(states[t, order, :3], kinds, colours, tip[t], num_slots)
                  for t in range(t_len)]
        slots.append(torch.from_numpy(np.stack(frames)))
        actions.append(torch.from_numpy(np.array(table["action"], np.float32).reshape(t_len, -1)))
        effector.append(torch.from_numpy(tip[:, :2].copy()))
        instr.append(data.instruction(e))
    spec = {"representation": "state", "layout": LAYOUT, "source": str(root),
            "num_slots": num_slots, "slot_dim": SLOT_DIM, "kinds": list(KINDS),
            "method": "privileged object states: position, kind, RGB colour; one slot per "
                      "object, ordered by initial position"}
    return Latents.from_episodes(slots, actions, effector, instr, spec)

