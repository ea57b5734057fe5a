"""Which checkpoints an agent loads for a task, and clear errors when they are not right.

The shipped checkpoints live in ``assets/checkpoints/NAME`` (``config.json``, weights,
``manifest.json``); ``assets/checkpoints/agents.json`` says which of them each agent uses on
each environment family::

    {"language_table": {"slotdit": {"slots": "slots_lt_block4_wide",
                                    "predictor": "slotdit_lt_block4_wide",
                                    "idm": "idm_lt_block4_wide"}, ...}, "cliport": {...}}

``SANDBOX_CHECKPOINTS`` points at another folder with the same layout (your own runs).
Each checkpoint's manifest names the task its data came from; a checkpoint whose environment
family differs from the env's is refused.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.checkpoint import MANIFEST, CheckpointError

if TYPE_CHECKING:
    from sandbox.dataset.reader import SandboxDataset

SHIPPED = Path(__file__).resolve().parents[2] / "assets" / "checkpoints"
INDEX = "agents.json"
ENV_VAR = "SANDBOX_CHECKPOINTS"


def checkpoint_root() -> Path:
    return Path(os.environ.get(ENV_VAR) or SHIPPED)


def task_family(task_name: str) -> str:
    """``language_table`` or ``cliport``, from a registry or task name (``lt-...``,
    ``cliport-...``)."""
    return "cliport" if task_name.startswith("cliport") else "language_table"


def read_manifest(folder: Path) -> dict[str, Any]:
    path = folder / MANIFEST
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path} is corrupt (not JSON: {exc})") from exc


def resolve(agent: str, family: str, root: Path | None = None) -> dict[str, Path]:
    """The checkpoint folders (by role) that ``agent`` uses on ``family``; raises
    ``CheckpointError`` naming what is missing and what there is."""
    root = checkpoint_root() if root is None else Path(root)
    index_path = root / INDEX
    if not index_path.is_file():
        raise CheckpointError(
            f"no checkpoint index {index_path}; agent {agent!r} needs trained checkpoints "
            f"(ship them with `python -m agents ship`, or set {ENV_VAR} to a folder that has "
            f"an {INDEX})")
    try:
        index = json.loads(index_path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{index_path} is corrupt (not JSON: {exc})") from exc
    have = {f: sorted(a) for f, a in index.items() if isinstance(a, dict)}
    entry = index.get(family, {}).get(agent)
    if entry is None:
        offered = ", ".join(f"{a} on {f}" for f, agents in have.items() for a in agents)
        raise CheckpointError(
            f"no checkpoints for agent {agent!r} on {family} tasks in {index_path}; "
            f"there are: {offered or 'none'}")
    folders = {}
    for role, name in entry.items():
        folder = root / name
        if not (folder / "config.json").is_file():
            raise CheckpointError(f"agent {agent!r} needs its {role} checkpoint {folder}, "
                                  f"which is missing (no config.json)")
        trained_on = read_manifest(folder).get("task")
        if trained_on and task_family(trained_on) != family:
            raise CheckpointError(
                f"checkpoint {folder} was trained on {trained_on!r} ({task_family(trained_on)}); "
                f"it cannot drive a {family} task")
        folders[role] = folder
    return folders


def _trained_on(folder: Path) -> dict[str, Any]:
    """What a slot checkpoint was trained on: its manifest, else (a run folder, not shipped)
    its training data's ``generate.json``."""
    from agents.ship import data_source

    folder = Path(folder)
    manifest = read_manifest(folder)
    if manifest:
        return manifest
    config = folder / "config.json"
    return data_source(json.loads(config.read_text()) if config.is_file() else {})


def image_size(folder: Path) -> tuple[int, int] | None:
    """The frame size of the data a slot checkpoint was trained on."""
    size = _trained_on(folder).get("image_size")
    return None if size is None else (int(size[0]), int(size[1]))


def framing(folder: Path) -> str:
    """How the frames a slot checkpoint was trained on were framed (``sandbox.render``);
    ``crop`` for those from before framing was recorded."""
    from sandbox.render import LEGACY_FRAMING

    return _trained_on(folder).get("framing") or LEGACY_FRAMING


def check_framing(slot_checkpoint: str | Path, data: SandboxDataset) -> None:
    """Refuse to encode frames framed otherwise than the slot model's training frames (e.g. the
    full view squashed for a model that saw centre crops): its slots would be off, silently."""
    trained = framing(Path(slot_checkpoint))
    if trained != data.framing:
        raise ValueError(f"{data.root} was framed {data.framing!r}, the slot model "
                         f"{slot_checkpoint} was trained on {trained!r} frames; generate the "
                         f"data with --framing {trained}")
