"""Weights in shards of a bounded size: a model's state as float16 safetensors files of at
most ``max_bytes`` each, listed with their sha256, so that weights trained on a machine whose
output comes back in files of a few MiB can be carried home and checked there."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from sandbox.atomic import atomic_path

SHARD_BYTES = 16 * 2**20
HEADER_ROOM = 256 * 2**10          # what safetensors' JSON header may take of a shard


class ShardError(ValueError):
    """A shard that is missing, damaged (its sha256 differs) or too large."""


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_shards(folder: str | Path, prefix: str, state: dict[str, torch.Tensor],
                 max_bytes: int = SHARD_BYTES) -> list[dict[str, Any]]:
    """``state`` (floating tensors as float16) in files ``PREFIX-NNN.safetensors`` of at most
    ``max_bytes``; returns [{"file", "bytes", "sha256", "tensors"}] in order."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    room = max_bytes - HEADER_ROOM
    groups: list[dict[str, torch.Tensor]] = [{}]
    used = 0
    for name, t in state.items():
        t = (t.half() if t.is_floating_point() else t).detach().cpu().contiguous()
        size = t.numel() * t.element_size()
        if size > room:
            raise ShardError(f"tensor {name} takes {size} bytes, more than a shard of "
                             f"{max_bytes} bytes holds")
        if used + size > room and groups[-1]:
            groups.append({})
            used = 0
        groups[-1][name] = t
        used += size
    entries = []
    for i, group in enumerate(groups):
        path = folder / f"{prefix}-{i:03d}.safetensors"
        with atomic_path(path) as tmp:
            save_file(group, str(tmp))
        entries.append({"file": path.name, "bytes": path.stat().st_size,
                        "sha256": _digest(path), "tensors": len(group)})
    return entries


def read_shards(folder: str | Path, entries: list[dict[str, Any]]) -> dict[str, torch.Tensor]:
    """The state the shards ``entries`` of ``folder`` hold (float16 as written), each checked
    against its sha256."""
    state: dict[str, torch.Tensor] = {}
    for entry in entries:
        path = Path(folder) / entry["file"]
        if not path.is_file():
            raise ShardError(f"shard {path} is missing")
        if _digest(path) != entry["sha256"]:
            raise ShardError(f"shard {path} is damaged: its sha256 is not the manifest's")
        state.update(load_file(str(path)))
    return state
