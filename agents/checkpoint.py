"""Model checkpoints: weights as safetensors, the config as JSON, both written atomically.

A checkpoint is a folder: ``model.safetensors`` (the weights), ``config.json`` (``kind``, the
model config, and facts such as the task it was trained for), and, while training,
``train_state.pt`` (optimiser, step, wall time) for resuming. Loading checks the kind and names
what is missing or wrong. ``agents ship`` adds ``manifest.json`` (what the weights were trained
on, scores, reproducing commands, and ``weights_sha256``: the SHA-256 of each weights file's
bytes). Loading checks the weights against that hash (a folder without a manifest, e.g. a
training run, is not checked by hash) and that every tensor is finite, naming the file when
they are damaged.

Which checkpoints an agent loads for a task: the shipped ones live in
``assets/checkpoints/NAME``; ``assets/checkpoints/agents.json`` says which of them each agent
uses on each environment family::

    {"language_table": {"slotdit": {"slots": "slots_lt_block4_wide",
                                    "predictor": "slotdit_lt_block4_wide",
                                    "idm": "idm_lt_block4_wide"}, ...}, "cliport": {...}}

``SANDBOX_CHECKPOINTS`` points at another folder with the same layout (your own runs). Each
checkpoint's manifest names the task its data came from; a checkpoint whose environment family
differs from the env's is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from sandbox.atomic import atomic_path, write_text_atomic
from sandbox.registry import get_task
from sandbox.render import LEGACY_FRAMING

if TYPE_CHECKING:
    from sandbox.dataset.reader import SandboxDataset

WEIGHTS = "model.safetensors"
CONFIG = "config.json"
TRAIN_STATE = "train_state.pt"
COMPACT_TRAIN_STATE = "train_state.safetensors"
MANIFEST = "manifest.json"   # written by `agents ship`
HASHES = "weights_sha256"    # in the manifest: {weights file name: SHA-256 hex of its bytes}
SHIP_HINT = "ship the run with `python -m agents ship RUN --dest FOLDER`"


class CheckpointError(ValueError):
    pass


def save_weights(folder: str | Path, model: torch.nn.Module, exclude: tuple[str, ...] = ()) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()
             if not k.startswith(exclude)}
    with atomic_path(folder / WEIGHTS) as tmp:
        save_file(state, str(tmp))


def save_config(folder: str | Path, kind: str, config: dict[str, Any], **facts: Any) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_text_atomic(folder / CONFIG, json.dumps({"kind": kind, "config": config, **facts},
                                                  indent=2) + "\n")


def read_config(folder: str | Path, kind: str) -> dict[str, Any]:
    folder = Path(folder)
    path = folder / CONFIG
    if not folder.is_dir():
        raise CheckpointError(f"checkpoint {folder} does not exist (a folder with {CONFIG} "
                              f"and {WEIGHTS})")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {folder} has no {CONFIG}")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"checkpoint {path} is not valid JSON: {exc}") from exc
    if meta.get("kind") != kind:
        raise CheckpointError(f"checkpoint {folder} holds a {meta.get('kind')!r} model, "
                              f"expected {kind!r}")
    return meta


@contextmanager
def config_errors(folder: str | Path, what: str) -> Iterator[None]:
    """Inside: a config that does not parse (KeyError, TypeError, ValueError) becomes a
    ``CheckpointError`` naming the checkpoint and what it holds."""
    try:
        yield
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"checkpoint {folder}: bad {what} config: {exc}") from exc


def file_sha256(path: str | Path) -> str:
    """The SHA-256 (hex) of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def weights_hashes(folder: str | Path) -> dict[str, str]:
    """The manifest's ``weights_sha256``: each ``*.safetensors`` file of ``folder`` by name."""
    return {w.name: file_sha256(w) for w in sorted(Path(folder).glob("*.safetensors"))}


def verify_hash(path: Path) -> None:
    """Refuse a weights file whose bytes differ from the hash its folder's manifest records; a
    folder without a manifest (a training run) or a manifest without hashes is not checked."""
    expected = read_manifest(path.parent).get(HASHES)
    if not isinstance(expected, dict) or path.name not in expected:
        return
    actual = file_sha256(path)
    if actual != expected[path.name]:
        raise CheckpointError(
            f"checkpoint weights {path} are damaged: their SHA-256 is {actual[:16]}..., "
            f"{path.parent / MANIFEST} records {str(expected[path.name])[:16]}...; restore the "
            f"file (e.g. from git) or {SHIP_HINT}")


def check_finite(path: Path, state: dict[str, torch.Tensor]) -> None:
    bad = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise CheckpointError(f"checkpoint weights {path} hold NaN or infinite values in "
                              f"{len(bad)} tensors ({', '.join(bad[:5])}"
                              f"{', ...' if len(bad) > 5 else ''}): the file is damaged or the "
                              f"training diverged")


def read_weights(folder: str | Path) -> dict[str, torch.Tensor]:
    """The tensors of the folder's ``model.safetensors``, checked against the manifest's hash
    and for finiteness; ``CheckpointError`` naming the file otherwise."""
    path = Path(folder) / WEIGHTS
    if not path.is_file():
        raise CheckpointError(f"checkpoint {folder} has no {WEIGHTS}")
    try:
        state = load_file(str(path))
    except Exception as exc:  # safetensors raises its own error types for corrupt files
        raise CheckpointError(f"checkpoint weights {path} cannot be read: {exc}") from exc
    verify_hash(path)
    check_finite(path, state)
    return state


def load_weights(folder: str | Path, model: torch.nn.Module, strict_prefixes: tuple[str, ...] = (),
                 adapt: Callable[[dict[str, torch.Tensor]], dict[str, torch.Tensor]] | None = None
                 ) -> None:
    """Load ``model.safetensors`` (``read_weights``: verified) into ``model``; keys under
    ``strict_prefixes`` may be absent (frozen parts saved elsewhere, e.g. a pretrained
    backbone). ``adapt`` maps the stored weights to the model's layout first (e.g. a deeper
    network grown from them)."""
    path = Path(folder) / WEIGHTS
    state = read_weights(folder)
    if adapt is not None:
        state = adapt(state)
    try:
        missing, unexpected = model.load_state_dict(state, strict=False)
    except RuntimeError as exc:      # shape mismatches
        raise CheckpointError(f"checkpoint {path} does not match the model built from its "
                              f"config: {str(exc).splitlines()[-1].strip()}") from exc
    missing = [k for k in missing if not k.startswith(strict_prefixes)]
    if missing or unexpected:
        raise CheckpointError(f"checkpoint {path} does not match the model: missing "
                              f"{missing[:5]}{'...' if len(missing) > 5 else ''}, unexpected "
                              f"{unexpected[:5]}{'...' if len(unexpected) > 5 else ''}")


def weights_digest(folder: str | Path) -> str:
    """The first 16 hex digits of the SHA-256 of the folder's ``*.safetensors`` files."""
    digest = hashlib.sha256()
    for w in sorted(Path(folder).glob("*.safetensors")):
        digest.update(w.read_bytes())
    return digest.hexdigest()[:16]


def lineage(meta: dict[str, Any]) -> dict[str, Any]:
    """Steps and minutes of a run, counting those of the checkpoint it was fine-tuned from
    (``init`` in its config records how much training that checkpoint already had)."""
    steps, minutes = meta.get("steps") or 0, round(float(meta.get("wall_s", 0.0)) / 60, 1)
    init = meta.get("init")
    if not init:
        return {"trained_steps": meta.get("steps"), "training_wall_minutes": minutes}
    base_steps = init.get("trained_steps") or init.get("steps") or 0
    base_minutes = init.get("training_wall_minutes") or 0.0
    return {"trained_steps": base_steps + steps,
            "training_wall_minutes": round(base_minutes + minutes, 1),
            "fine_tuned_from": {**init, "trained_steps": base_steps,
                                "training_wall_minutes": base_minutes, "fine_tune_steps": steps}}


def read_init(init: str | Path, kind: str, config: dict[str, Any], spec: dict[str, Any],
              keys: tuple[str, ...] = ("representation", "names")) -> dict[str, Any]:
    """The config of a checkpoint to fine-tune from, checked against this run's architecture
    (``config``) and latents (``spec``, on ``keys``)."""
    meta = read_config(init, kind)
    diff = sorted(k for k, v in config.items() if meta["config"].get(k) != v)
    if diff:
        raise CheckpointError(f"--init {init} is another architecture: " + ", ".join(
            f"{k} {meta['config'].get(k)!r} there, {config[k]!r} here" for k in diff))
    check_latents(f"--init {init}", meta, spec, keys)
    return meta


def check_latents(what: str, meta: dict[str, Any], spec: dict[str, Any], keys: tuple[str, ...],
                  ours: str = "these") -> None:
    """Refuse a checkpoint (``meta``, named ``what``) trained on latents whose spec differs
    from ``spec`` on ``keys``."""
    theirs = meta.get("latents", {})
    for key in keys:
        if theirs.get(key) != spec.get(key):
            raise CheckpointError(f"{what} was trained on latents with {key} "
                                  f"{theirs.get(key)!r}; {ours} have {spec.get(key)!r}")


def init_fact(init: str | Path, meta: dict[str, Any]) -> dict[str, Any]:
    """What a fine-tuned run records of its init: where, which weights, and how much training
    they already had (counted from the init's own config, as its shipped manifest is)."""
    totals = lineage(meta)
    return {"folder": str(init), "steps": meta.get("steps"),
            "weights_sha256": weights_digest(init),
            "trained_steps": totals.get("trained_steps"),
            "training_wall_minutes": totals.get("training_wall_minutes")}


def save_train_state(folder: str | Path, state: dict[str, Any]) -> None:
    with atomic_path(Path(folder) / TRAIN_STATE) as tmp:
        torch.save(state, tmp)


def save_compact_train_state(folder: str | Path, models: dict[str, torch.nn.Module],
                             step: int, wall_s: float) -> Path:
    """The compact training state: each model's parameters and buffers in float16 (by
    ``name.``), the step and the wall seconds, in one safetensors file; no optimiser state.
    A full state of the same run, if there is one, is removed (the compact one is newer)."""
    tensors = {f"{name}.{k}": (v.half() if v.is_floating_point() else v).detach().cpu()
               .contiguous() for name, model in models.items()
               for k, v in model.state_dict().items()}
    path = Path(folder) / COMPACT_TRAIN_STATE
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={"step": str(int(step)),
                                               "wall_s": repr(float(wall_s)),
                                               "optimizer": "not kept"})
    (Path(folder) / TRAIN_STATE).unlink(missing_ok=True)
    return path


def load_compact_train_state(folder: str | Path
                             ) -> tuple[dict[str, torch.Tensor], dict[str, Any]] | None:
    """(tensors by ``name.key``, {"step", "wall_s"}) of ``folder``'s compact training state;
    None without one."""
    path = Path(folder) / COMPACT_TRAIN_STATE
    if not path.is_file():
        return None
    with safe_open(str(path), "pt") as f:
        meta = f.metadata() or {}
    return load_file(str(path)), {"step": int(meta["step"]), "wall_s": float(meta["wall_s"])}


def load_train_state(folder: str | Path) -> dict[str, Any] | None:
    """The training state in ``folder`` (None without one), on the CPU whatever device wrote
    it: a run resumes on any device."""
    path = Path(folder) / TRAIN_STATE
    return torch.load(path, weights_only=False, map_location="cpu") if path.is_file() else None


# -- which checkpoints an agent loads, and what they were trained on --------------------------
SHIPPED = Path(__file__).resolve().parents[1] / "assets" / "checkpoints"
INDEX = "agents.json"
ENV_VAR = "SANDBOX_CHECKPOINTS"


def checkpoint_root() -> Path:
    return Path(os.environ.get(ENV_VAR) or SHIPPED)


def task_family(task_name: str) -> str:
    """The environment family (``TaskSpec.family``, e.g. ``language_table``, ``cliport``) of a
    registered task, e.g. the one a checkpoint's data came from."""
    return get_task(task_name).family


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
    folder = Path(folder)
    manifest = read_manifest(folder)
    if manifest:
        return manifest
    config = folder / "config.json"
    return data_source(json.loads(config.read_text()) if config.is_file() else {})


def image_size(folder: Path) -> tuple[int, int] | None:
    """The frame size of the data a slot checkpoint was trained on; ``CheckpointError`` when
    neither its manifest nor its training data's ``generate.json`` is there to say."""
    trained_on = _trained_on(folder)
    if not trained_on:
        raise CheckpointError(
            f"checkpoint {folder} has no {MANIFEST}, which records the task, image size and "
            f"framing it was trained on, and the generate.json of its training data is not "
            f"there either; {SHIP_HINT} (writes the manifest)")
    size = trained_on.get("image_size")
    return None if size is None else (int(size[0]), int(size[1]))


def framing(folder: Path) -> str:
    """How the frames a slot checkpoint was trained on were framed (``sandbox.render``);
    ``crop`` for those from before framing was recorded."""
    return _trained_on(folder).get("framing") or LEGACY_FRAMING


def check_framing(slot_checkpoint: str | Path, data: SandboxDataset) -> None:
    """Refuse to encode frames framed otherwise than the slot model's training frames (e.g. the
    full view squashed for a model that saw centre crops): its slots would be off, silently."""
    trained = framing(Path(slot_checkpoint))
    if trained != data.framing:
        raise ValueError(f"{data.root} was framed {data.framing!r}, the slot model "
                         f"{slot_checkpoint} was trained on {trained!r} frames; generate the "
                         f"data with --framing {trained}")


def data_source(meta: dict[str, Any]) -> dict[str, Any]:
    """The task, frame size and framing of the dataset a run trained on, from its
    ``generate.json`` (the slot model's ``data``, or the latents' ``source``); empty when it is
    not found."""
    root = meta.get("data") or meta.get("latents", {}).get("source")
    path = Path(root) / "generate.json" if root else None
    if path is None or not path.is_file():
        return {}
    gen = json.loads(path.read_text())
    gen.setdefault("framing", LEGACY_FRAMING)
    return {"task": gen.get("task"), "image_size": gen.get("image_size"),
            "framing": gen["framing"],
            "dataset": {k: gen.get(k) for k in ("task", "split", "seed", "image_size", "framing",
                                                 "agent")}}
