"""Object states read out of image slots: what lets a state-slot planner run from the camera.

``StateReadout`` is a per-slot MLP: each slot (D) of the frozen slot model -> the pose part of
the state-slot layout (``[x, y, cos yaw, sin yaw]``, normalised as
``agents.latents.state_frame_slots`` does) and logits over the state-slot names plus
``none`` (a background slot). It is trained frame by frame on a dataset's slot latents and its
state latents (``agents.readout.train``). Slots carry no fixed identity, so each frame's
slots are matched to its objects by the Hungarian algorithm on name cross-entropy + pose L1
(DETR's set loss); slots left over learn ``none``.

At run time ``to_state_slots`` gives each object on the table (and the effector) the slot
most likely to be it (Hungarian on the negative log-probabilities) and writes that slot's
pose into the state-slot layout, so the state predictor and IDM read it as they read the
privileged state.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import nn

from agents import checkpoint as ckpt
from agents.config import ConfigMixin
from agents.state_slots import STATE_CENTRE, STATE_SCALE, state_frame_slots

KIND = "state-readout"
POSE = 4          # x, y, cos yaw, sin yaw (the effector's yaw values are 0)
CM = torch.tensor(STATE_SCALE) * 100.0     # a pose's normalised x, y -> centimetres


@dataclass(frozen=True)
class ReadoutConfig(ConfigMixin):
    slot_dim: int = 64
    names: tuple[str, ...] = ()       # the state-slot names, "effector" last
    hidden: int = 256
    depth: int = 3                    # linear layers

    def __post_init__(self) -> None:
        if not self.names or self.names[-1] != "effector":
            raise ValueError(f"readout names must be the state-slot names with 'effector' last, "
                             f"got {list(self.names)}")
        if self.depth < 2:
            raise ValueError(f"depth must be at least 2 layers, got {self.depth}")


class StateReadout(nn.Module):
    """Slots (..., S, D) -> poses (..., S, 4) and name logits (..., S, len(names) + 1)."""

    def __init__(self, cfg: ReadoutConfig) -> None:
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = [nn.LayerNorm(cfg.slot_dim)]
        width = cfg.slot_dim
        for _ in range(cfg.depth - 1):
            layers += [nn.Linear(width, cfg.hidden), nn.GELU()]
            width = cfg.hidden
        layers.append(nn.Linear(width, POSE + len(cfg.names) + 1))
        self.net = nn.Sequential(*layers)

    @property
    def none_index(self) -> int:
        return len(self.cfg.names)

    def forward(self, slots: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.net(slots)
        return out[..., :POSE], out[..., POSE:]


def hungarian(cost: np.ndarray) -> np.ndarray:
    """(B, S, K) costs of slot s for object k -> (B, K) the slot given to each object."""
    out = np.empty((cost.shape[0], cost.shape[2]), np.int64)
    for b in range(len(cost)):
        rows, cols = linear_sum_assignment(cost[b])
        out[b, cols] = rows
    return out


def name_cost(logits: torch.Tensor, names: torch.Tensor) -> torch.Tensor:
    """-log p(name k | slot s): (B, S, K) for logits (B, S, C) and object names (B, K)."""
    logp = logits.detach().log_softmax(-1)
    return -torch.gather(logp, 2, names[:, None, :].expand(-1, logp.shape[1], -1))


def choose(logits: torch.Tensor, names: torch.Tensor) -> np.ndarray:
    """The slot read for each named object at run time (by name alone): (B, K)."""
    return hungarian(name_cost(logits, names).numpy())


def match(pose: torch.Tensor, logits: torch.Tensor, target_pose: torch.Tensor,
          target_name: torch.Tensor, pose_weight: float) -> np.ndarray:
    """Training's matching: (B, K) the slot of each object (names (B, K), poses (B, K, 4)),
    by Hungarian on -log p(name) + weight * pose L1."""
    pose_cost = (pose.detach()[:, :, None] - target_pose[:, None]).abs().sum(-1)  # (B, S, K)
    return hungarian((name_cost(logits, target_name) + pose_weight * pose_cost).numpy())


def state_targets(state: torch.Tensor, names: tuple[str, ...]) -> tuple[torch.Tensor,
                                                                        torch.Tensor]:
    """State slots (B, S, 4 + len(names)) -> each frame's objects: poses (B, K, 4) and name
    indices (B, K). Every frame must have the same K objects (one dataset of one task)."""
    onehot = state[..., POSE:]
    if onehot.shape[-1] != len(names):
        raise ValueError(f"state latents have {onehot.shape[-1]} names, the readout {len(names)}")
    present = onehot.sum(-1) > 0.5                                            # (B, S)
    counts = present.sum(1)
    if not bool((counts == counts[0]).all()):
        raise ValueError(f"frames hold different numbers of objects ({sorted(set(counts.tolist()))});"
                         f" the readout trains on one task's frames")
    k = int(counts[0])
    order = torch.argsort((~present).to(torch.int8), dim=1, stable=True)[:, :k]  # present first
    pose = torch.gather(state[..., :POSE], 1, order[..., None].expand(-1, -1, POSE))
    name = torch.gather(onehot.argmax(-1), 1, order)
    return pose, name


@torch.no_grad()
def to_state_slots(readout: StateReadout, slots: torch.Tensor, objects: list[str],
                   num_slots: int) -> torch.Tensor:
    """One frame's image slots (S, D) -> state slots (num_slots, 4 + len(names)) for
    ``objects`` (the objects on the table, in the state layout's order) and the effector."""
    names = list(readout.cfg.names)
    wanted = list(objects) + ["effector"]
    unknown = sorted(set(wanted) - set(names))
    if unknown:
        raise ValueError(f"objects {unknown} are not among the readout's names {names}")
    if len(wanted) > slots.shape[0]:
        raise ValueError(f"{len(wanted)} objects (with the effector) but only {slots.shape[0]} "
                         f"slots to read them from")
    pose, logits = readout(slots.float()[None])
    wanted_idx = torch.tensor([[names.index(w) for w in wanted]])
    chosen = pose[0, choose(logits, wanted_idx)[0]].double().numpy()            # (K, 4)
    cx, cy = STATE_CENTRE
    sx, sy = STATE_SCALE
    xy = np.stack([chosen[:, 0] * sx + cx, chosen[:, 1] * sy + cy], 1)
    yaw = np.arctan2(chosen[:, 3], chosen[:, 2])
    out = state_frame_slots(xy[:-1], yaw[:-1], list(objects), xy[-1], names, num_slots)
    return torch.from_numpy(out)


def save_readout(folder: Path, model: StateReadout, **facts: Any) -> None:
    ckpt.save_weights(folder, model)
    ckpt.save_config(folder, KIND, asdict(model.cfg), **facts)


def load_readout(folder: str | Path) -> tuple[StateReadout, dict[str, Any]]:
    """The readout and its config (which records the slot model and state layout it reads)."""
    meta = ckpt.read_config(folder, KIND)
    with ckpt.config_errors(folder, "readout"):
        cfg = ReadoutConfig.from_dict(meta["config"])
    model = StateReadout(cfg)
    ckpt.load_weights(folder, model)
    return model.eval(), meta


def _same_slot_model(theirs: str, ours: str, digest: str | None) -> bool:
    """The same slot model: the same folder, or (named from elsewhere) the same weights."""
    if theirs and ours and Path(theirs).resolve() == Path(ours).resolve():
        return True
    return bool(digest and ours and Path(ours).is_dir() and ckpt.weights_digest(ours) == digest)


def load_readout_of(folder: str | Path, spec: dict[str, Any], what: str, ours: str
                    ) -> StateReadout:
    """The readout in ``folder`` (named ``what`` in errors), refused unless it reads the
    latents of ``spec`` (named ``ours``): image slots of the slot model it was trained on."""
    readout, meta = load_readout(folder)
    if spec.get("representation") != "slots":
        raise ckpt.CheckpointError(f"{what} {folder} reads image slots; {ours} are "
                                   f"{spec.get('representation')!r}")
    if readout.cfg.slot_dim != spec.get("slot_dim"):
        raise ckpt.CheckpointError(f"{what} {folder} reads {readout.cfg.slot_dim}-D slots; "
                                   f"{ours} have {spec.get('slot_dim')}-D")
    theirs, slots = meta.get("slot_checkpoint", ""), spec.get("slot_checkpoint", "")
    if not _same_slot_model(theirs, slots, meta.get("slot_weights_sha256")):
        raise ckpt.CheckpointError(f"{what} {folder} reads the slots of {theirs!r}; {ours} "
                                   f"are of {slots!r}")
    return readout


def position_errors(readout: StateReadout, slots: torch.Tensor, true: torch.Tensor
                    ) -> torch.Tensor:
    """How far apart the readout reads each object in ``slots`` and in the ``true`` slots it
    stands for (both (..., S, D), slot for slot): (..., len(names)) centimetres, each object's
    slot being the true frame's slot most likely to be it (per name, not matched jointly)."""
    got, _ = readout(slots.float())
    want, logits = readout(true.float())
    slot = logits[..., :readout.none_index].argmax(-2)                        # (..., K)
    d = ((got[..., :2] - want[..., :2]) * CM.to(got)).norm(dim=-1)            # (..., S)
    return torch.gather(d, -1, slot)
