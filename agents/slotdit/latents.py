"""Per-frame latents of a dataset for the predictor and the IDM: slots or privileged states.

``encode_slots`` runs a frozen stage-1 slot model over every episode, frame by frame with its
transition (``encoding="recurrent"``), or each frame afresh from the initial slots
(``"fresh"``, which does not drift over long closed-loop episodes; the agent's observer encodes
the same way, ``agents.control.observers.ImageObserver``), from a seeded initial sample per
episode. ``state_slots``
arranges the privileged object states as one slot per object, so the same DiT can be trained on
oracle object-centric latents: ``[x, y, cos yaw, sin yaw, one-hot name]`` for each object on the
table and ``[x, y, 0, 0, one-hot 'effector']`` for the end effector, positions centred on the
workspace and scaled to about unit range.

Both give a ``Latents``: ``slots`` (N, S, D) float32 over all frames of all episodes,
``offsets`` (E + 1) episode boundaries, ``actions`` (N, A), ``effector`` (N, 2), per-episode
instructions and a description, saved as one safetensors file with JSON metadata.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from tqdm import tqdm

from sandbox.atomic import atomic_path
from sandbox.dataset.reader import SandboxDataset

# Workspace centre and half-extent of the LanguageTable board (metres) for state slots.
STATE_CENTRE = (0.375, 0.0)
STATE_SCALE = (0.15, 0.3)


def latent_files(files: str | Path | list[str | Path]) -> list[str | Path]:
    """A latents path, or several, as a list (commands that train on several files)."""
    return [files] if isinstance(files, (str, Path)) else list(files)


def episode_offsets(lengths) -> torch.Tensor:
    """(E + 1,) int64 episode boundaries from the episodes' frame counts."""
    return torch.tensor(np.concatenate([[0], np.cumsum(lengths)]), dtype=torch.int64)


@dataclass
class Latents:
    slots: torch.Tensor                 # (N, S, D)
    offsets: torch.Tensor               # (E + 1,) int64
    actions: torch.Tensor               # (N, A)
    effector: torch.Tensor              # (N, 2)
    instructions: list[str]
    spec: dict[str, Any] = field(default_factory=dict)   # representation, source, checkpoint

    @property
    def num_episodes(self) -> int:
        return len(self.offsets) - 1

    def episode(self, e: int) -> slice:
        return slice(int(self.offsets[e]), int(self.offsets[e + 1]))

    def length(self, e: int) -> int:
        return int(self.offsets[e + 1] - self.offsets[e])

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"instructions": json.dumps(self.instructions), "spec": json.dumps(self.spec)}
        with atomic_path(path) as tmp:
            save_file({"slots": self.slots.contiguous(), "offsets": self.offsets,
                       "actions": self.actions.contiguous(),
                       "effector": self.effector.contiguous()}, str(tmp), metadata=meta)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Latents":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no latents at {path}; make them with `python -m agents "
                                    f"encode-latents`")
        from safetensors import safe_open

        with safe_open(str(path), "pt") as f:
            meta = f.metadata() or {}
        if "instructions" not in meta:
            raise ValueError(f"{path} is not a latents file (no instructions in its metadata)")
        t = load_file(str(path))
        return cls(t["slots"], t["offsets"], t["actions"], t["effector"],
                   json.loads(meta["instructions"]), json.loads(meta.get("spec", "{}")))

    @classmethod
    def from_episodes(cls, slots: list[torch.Tensor], actions: list[torch.Tensor],
                      effector: list[torch.Tensor], instructions: list[str],
                      spec: dict[str, Any]) -> "Latents":
        """Latents from per-episode tensors (each (T_e, ...)), concatenated in order."""
        return cls(torch.cat(slots), episode_offsets([len(x) for x in slots]),
                   torch.cat(actions), torch.cat(effector), list(instructions), spec)

    def split(self, episodes: list[int]) -> "Latents":
        parts = [self.episode(e) for e in episodes]
        lengths = [p.stop - p.start for p in parts]
        offsets = episode_offsets(lengths)
        cat = lambda x: torch.cat([x[p] for p in parts])  # noqa: E731
        return Latents(cat(self.slots), offsets, cat(self.actions), cat(self.effector),
                       [self.instructions[e] for e in episodes], dict(self.spec))

    def held_out(self) -> tuple["Latents", "Latents"]:
        """(train, validation): the last 10% of the episodes (at least one) held out."""
        k = max(1, self.num_episodes // 10)
        return (self.split(list(range(self.num_episodes - k))),
                self.split(list(range(self.num_episodes - k, self.num_episodes))))

    def strided(self, stride: int) -> "Latents":
        """Every ``stride``-th frame of each episode from its first, and its last frame (the
        settled scene), with those rows' actions; the spec records ``frame_stride``. For a
        predictor that should look further ahead per generated frame (CLIPort's open loop)."""
        if stride < 1:
            raise ValueError(f"frame stride must be at least 1, got {stride}")
        spec = {**self.spec, "frame_stride": int(self.spec.get("frame_stride", 1)) * stride}
        return self._frames(lambda lo, hi: np.unique(np.r_[np.arange(lo, hi, stride), hi - 1]),
                            spec)

    def rested(self, frames: int) -> "Latents":
        """Each episode followed by ``frames`` copies of its last frame (the settled scene at
        rest, with that row's action); the spec records ``rest_frames``. Training windows only
        start where a whole window fits, so without them an episode shorter than a window
        gives none, and no window starts at the last pick-and-place of an episode: the very
        plan CLIPort's open loop makes from it."""
        if frames < 0:
            raise ValueError(f"rest frames must be at least 0, got {frames}")
        spec = {**self.spec, "rest_frames": int(self.spec.get("rest_frames", 0)) + frames}
        return self._frames(lambda lo, hi: np.r_[np.arange(lo, hi), np.full(frames, hi - 1)],
                            spec)

    def _frames(self, rows, spec: dict[str, Any]) -> "Latents":
        """The same episodes made of the rows ``rows(lo, hi)`` picks from each episode's
        global rows [lo, hi) (in order, repeats allowed), with ``spec``."""
        picked = [rows(int(self.offsets[e]), int(self.offsets[e + 1]))
                  for e in range(self.num_episodes)]
        idx = torch.as_tensor(np.concatenate(picked))
        return Latents(self.slots[idx], episode_offsets([len(p) for p in picked]),
                       self.actions[idx], self.effector[idx], list(self.instructions), spec)

    @classmethod
    def concat(cls, parts: list["Latents"]) -> "Latents":
        """The episodes of several latents files of one slot layout, in order; the first's
        spec."""
        shapes = {tuple(p.slots.shape[1:]) + tuple(p.actions.shape[1:]) for p in parts}
        if len(shapes) != 1:
            raise ValueError(f"latents of different layouts (slots, slot values, action "
                             f"values): {sorted(shapes)}")
        lengths = np.concatenate([np.diff(p.offsets.numpy()) for p in parts])
        offsets = episode_offsets(lengths)
        return Latents(torch.cat([p.slots for p in parts]), offsets,
                       torch.cat([p.actions for p in parts]),
                       torch.cat([p.effector for p in parts]),
                       [t for p in parts for t in p.instructions], dict(parts[0].spec))


def _episode_rows(data: SandboxDataset, e: int) -> tuple[np.ndarray, np.ndarray]:
    table = data.table(e)
    return (np.array(table["action"], np.float32).reshape(data.length(e), -1),
            np.array(table["state"], np.float32).reshape(data.length(e), -1)[:, :2].copy())


# How a frame's slots are found: from the previous frame's through the transition, or afresh.
ENCODINGS = ("recurrent", "fresh")


@torch.no_grad()
def encode_slots(model, root: str | Path, checkpoint: str = "", seed: int = 0,
                 max_episodes: int | None = None, progress: bool = True,
                 encoding: str = "recurrent", device: str | torch.device = "cpu") -> Latents:
    """Slots of every frame from a frozen slot model (``agents.slots.model.SlotModel``),
    encoded on ``device`` (agents.device; the model is moved there and the slots come back
    to the CPU)."""
    from agents.device import resolve
    from agents.slots.clips import EpisodeClips

    if encoding not in ENCODINGS:
        raise ValueError(f"encoding must be one of {', '.join(ENCODINGS)}, got {encoding!r}")
    model.eval().to(resolve(device))
    dev = next(model.parameters()).device
    data = SandboxDataset(root)
    if checkpoint:
        from agents.control.checkpoints import check_framing

        check_framing(checkpoint, data)
    clips = EpisodeClips.load(root, model.cfg, max_episodes, progress)
    slots, actions, effector = [], [], []
    for e, frames in enumerate(tqdm(clips.frames, desc="encoding slots", unit="ep",
                                    disable=not progress)):
        gen = torch.Generator().manual_seed(seed * 1_000_003 + e)
        frames = frames.to(dev)
        if encoding == "fresh":       # every frame a one-frame clip
            out = model.encode(frames[:, None], generator=gen, preprocessed=True)[:, 0]
        else:
            out = model.encode(frames[None], generator=gen, preprocessed=True)[0]
        slots.append(out.cpu())
        a, s = _episode_rows(data, e)
        actions.append(torch.from_numpy(a))
        effector.append(torch.from_numpy(s))
    spec = {"representation": "slots", "source": str(root), "slot_checkpoint": str(checkpoint),
            "num_slots": model.cfg.num_slots, "slot_dim": model.cfg.slot_dim,
            "method": model.cfg.method, "seed": seed, "encoding": encoding}
    return Latents.from_episodes(slots, actions, effector, clips.instructions, spec)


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
    order), or for a CLIPort dataset ``agents.slotdit.cliport_state``'s (``num_slots``)."""
    from agents.control.checkpoints import task_family

    data = SandboxDataset(root)
    if data.num_episodes and task_family(str(data.meta(0).get("task", ""))) == "cliport":
        from agents.slotdit import cliport_state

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
        a, s = _episode_rows(data, e)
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
