"""Entry-point factories (``[project.entry-points."sandbox.agents"]``) for the SlotDiT agents:

- ``slotdit``: image slots of the shipped slot model, SlotDiT on them, the IDM;
- ``slotdit-state``: the same pipeline on privileged state slots;
- ``slotdit-readout``: the state-slot pipeline from the camera: image slots read out to object
  states (``agents.readout``), then the state SlotDiT and IDM;
- ``gt-slots`` / ``gt-slots-state`` / ``gt-slots-readout``: the oracle's true future
  observations instead of SlotDiT.

Each is an ``AgentFactory`` (``sandbox.agent``), ``factory(env, seed, **options)``; options
(from ``sandbox eval --agent-option``) override ``ControlConfig`` fields, which start from the
task's planning loop (``TaskSpec.default_config()``), e.g. ``sampling_steps=10``, ``execute=4``
or ``device=cuda`` (SlotDiT samples on that GPU; the slot model, readout and IDM stay on the
CPU). Each factory also answers ``observation_size(task)``: the camera size its slot model was
trained on, or None when it needs no image, which the evaluator uses unless ``--image-size`` is
given, and ``observation_framing(task)``: how those frames were framed (unless ``--framing``).
"""

from __future__ import annotations

from dataclasses import fields, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import torch

from agents import cliport_state
from agents.checkpoint import (CheckpointError, framing, image_size, read_config, read_manifest,
                               read_weights, resolve, weights_digest)
from agents.compact_map import CompactMap
from agents.control.observers import (CLIPortStateObserver, ImageObserver, ReadoutObserver,
                                      StateObserver)
from agents.control.gt_slots import GTSlotsAgent
from agents.control.agent import ControlConfig, SlotDiTAgent
from agents.control.experimental import ExperimentalConfig, ExperimentalSlotDiTAgent
from agents.device import resolve as resolve_device
from agents.idm.train import load_idm
from agents.readout.model import load_readout
from agents.slotdit.predictor import load_predictor
from agents.slots.train import load_model
from sandbox.agent import AgentFactory
from sandbox.registry import TaskSpec, get_task


def control_config(task: TaskSpec, options: dict[str, Any]) -> ExperimentalConfig:
    """The agent's options: the task's planning loop (``TaskSpec.default_config()``) with the
    user's ``--agent-option`` strings cast to the fields' types; unknown names are refused."""
    valid = {f.name: f.type for f in fields(ExperimentalConfig)}
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown agent options {unknown}; valid: {', '.join(valid)}")
    words = ("mode", "guidance", "encode", "schedule", "device", "plan_noise",
             "select")
    cast = {k: (str(v) if k in words else
                None if str(v).lower() == "none" else
                float(v) if k in ("guidance_scale", "ensemble_decay") else int(v))
            for k, v in options.items()}
    return replace(ExperimentalConfig(**task.default_config()), **cast)


def paper_config(cfg: ExperimentalConfig) -> ControlConfig:
    """The options of the paper's loop in ``cfg`` (the experimental ones left out)."""
    return ControlConfig(**{f.name: getattr(cfg, f.name) for f in fields(ControlConfig)})


# Loaded once per process and shared by the episodes' agents (they keep their own state).
@lru_cache(maxsize=8)
def _slot_model(folder: Path):
    return load_model(folder)


@lru_cache(maxsize=8)
def _idm(folder: Path):
    return load_idm(folder)


@lru_cache(maxsize=8)
def _predictor(folder: Path, sampling_steps: int | None, guidance: str | None,
               schedule: str | None, device: str = "cpu"):
    return load_predictor(folder, sampling_steps, guidance, schedule).to(resolve_device(device))


@lru_cache(maxsize=8)
def _readout(folder: Path):
    return load_readout(folder)


def encoding(latents: dict[str, Any]) -> str:
    """How the image slots of ``latents`` were encoded (files from before the choice existed:
    recurrent)."""
    return latents.get("encoding", "recurrent")


def _image_observer(folders, latents: dict[str, Any], seed: int, cfg: ControlConfig,
                    default: str | None = None) -> ImageObserver:
    """Encodes as ``cfg.encode`` says, else as ``default``, else as the IDM's latents were;
    through their compact map where they are compact latents."""
    compact = CompactMap.from_spec(latents["compact"]) if "compact" in latents else None
    return ImageObserver(_slot_model(folders["slots"]), image_size(folders["slots"]), seed,
                         encode=cfg.encode or default or encoding(latents),
                         window=cfg.encode_window, compact=compact)


def _readout_observer(folders, latents: dict[str, Any], seed: int, cfg: ControlConfig,
                      default: str | None) -> ReadoutObserver:
    """Image slots (encoded as ``cfg.encode``, else ``default``, else recurrent, as the readout
    was trained) -> the IDM's state slots; refuses a readout of another slot model's slots or of
    another state layout."""
    if "slots" not in folders:
        raise CheckpointError("a readout agent needs a 'slots' checkpoint in its index entry")
    readout, meta = _readout(folders["readout"])
    trained_on = meta.get("slot_weights_sha256")
    if trained_on and trained_on != weights_digest(folders["slots"]):
        raise CheckpointError(f"readout {folders['readout']} was trained on the slots of "
                              f"{meta.get('slot_checkpoint')!r}, not of {folders['slots']} "
                              f"(weights differ)")
    if list(readout.cfg.names) != list(latents.get("names", ())):
        raise CheckpointError(f"readout {folders['readout']} reads {list(readout.cfg.names)}; "
                              f"the IDM's state slots are {latents.get('names')}")
    image = _image_observer(folders, {}, seed, cfg, default)
    return ReadoutObserver(image, readout, latents["num_slots"])


def _observer(folders, latents: dict[str, Any], seed: int, cfg: ControlConfig,
              ground_truth: bool):
    """The agent's observer. An image-slot SlotDiT agent encodes every frame afresh unless
    ``encode=recurrent``: its DiT sees only the newest frame's slots, and recurrent slots lose
    their objects over a long episode (Block-4 b2b at the paper's settings: 21.0% against
    10.0%). ``gt-slots`` encodes as its IDM's latents were, for its IDM reads pairs of encoded
    frames (recurrent IDM on fresh frames: 23 of the first 59 episodes, against 92.5%). The
    readout agents likewise: ``slotdit-readout`` fresh (45.5% against 38.0%),
    ``gt-slots-readout`` recurrent, as its readout was trained (94.5% against 91.5% fresh)."""
    default = None if ground_truth else "fresh"
    if "readout" in folders:
        return _readout_observer(folders, latents, seed, cfg, default)
    if latents.get("representation") == "state":
        if cfg.encode is not None:
            raise ValueError(f"encode={cfg.encode} applies to image slots; this agent observes "
                             f"privileged state slots")
        if latents.get("layout") == cliport_state.LAYOUT:
            return CLIPortStateObserver(latents["num_slots"])
        return StateObserver(latents["names"], latents["num_slots"])
    if "slots" not in folders:
        raise CheckpointError("an image-slot agent needs a 'slots' checkpoint in its index entry")
    return _image_observer(folders, latents, seed, cfg, default)


def _check_same_latents(a: dict[str, Any], b: dict[str, Any], what: str) -> None:
    for key in ("representation", "num_slots", "slot_dim", "encoding", "compact"):
        va, vb = ((encoding(a), encoding(b)) if key == "encoding" else
                  (a.get(key, {}).get("sha256"), b.get(key, {}).get("sha256"))
                  if key == "compact" else (a.get(key), b.get(key)))
        if va != vb:
            raise CheckpointError(f"{what}: the predictor and the IDM were trained on different "
                                  f"latents ({key}: {va!r} vs {vb!r})")


def _build(name: str, env, seed: int, options: dict[str, Any], ground_truth: bool):
    task = get_task(env.unwrapped.task.name)
    cfg = control_config(task, options)
    folders = resolve(name, task.family)
    idm = _idm(folders["idm"])
    idm_spec = _read_latents(folders["idm"])
    observer = _observer(folders, idm_spec, seed, cfg, ground_truth)
    if ground_truth:
        if cfg.experimental:
            raise ValueError(f"{name} acts on the oracle's true futures; the experimental "
                             f"planning options apply to SlotDiT's plans")
        return GTSlotsAgent(env, observer, idm, task.make_oracle, seed, paper_config(cfg),
                            image_size=observer.image_size)
    predictor = _predictor(folders["predictor"], cfg.sampling_steps, cfg.guidance,
                           cfg.schedule, cfg.device)
    _check_same_latents(predictor.spec, idm_spec, name)
    if cfg.experimental:                          # agents.control.experimental
        return ExperimentalSlotDiTAgent(observer, predictor, idm, env.action_space, seed, cfg)
    return SlotDiTAgent(observer, predictor, idm, env.action_space, seed, paper_config(cfg))


@lru_cache(maxsize=8)
def _read_latents(folder: Path) -> dict[str, Any]:
    return read_config(folder, "idm").get("latents", {})


def _size_for(name: str, task: TaskSpec):
    folders = resolve(name, task.family)
    latents = _read_latents(folders["idm"])
    if latents.get("representation") == "state":
        _check_state_names(latents, task)
        if "readout" not in folders:
            return None
    return image_size(folders["slots"])


def _framing_for(name: str, task: TaskSpec) -> str | None:
    """The framing of the frames the agent's slot model was trained on; None without one."""
    if _size_for(name, task) is None:
        return None
    return framing(resolve(name, task.family)["slots"])


@lru_cache(maxsize=16)
def _scene_objects(task: TaskSpec) -> tuple[str, ...]:
    """The objects a task's episodes may put on the table (``Task.scene_objects``)."""
    env = task.make_env(image_size=None)
    try:
        return env.unwrapped.task.scene_objects()
    finally:
        env.close()


def _check_state_names(latents: dict[str, Any], task: TaskSpec) -> None:
    """A state-slot checkpoint has one slot per object it was trained on: refuse a task whose
    scenes hold others (e.g. a Block-4 checkpoint on Block-8) before any episode runs."""
    unknown = sorted(set(_scene_objects(task)) - set(latents.get("names", ())))
    if unknown:
        raise CheckpointError(f"the state-slot checkpoint was trained on {latents.get('names')};"
                              f" {task.name} also has {unknown}")


def _provenance(name: str, task: TaskSpec) -> dict[str, Any]:
    """Each checkpoint the agent loads: its folder, the task it was trained on, its trained
    steps and a hash of its weights. The weights are verified (``read_weights``: the manifest's
    hash, finite tensors) so that the evaluator, which asks before any episode, stops on a
    damaged file there rather than mid-run."""
    out = {}
    for role, folder in resolve(name, task.family).items():
        read_weights(folder)
        manifest = read_manifest(folder)
        out[role] = {"folder": str(folder), "task": manifest.get("task"),
                     "trained_steps": manifest.get("trained_steps"),
                     "weights_sha256": weights_digest(folder)}
    return out


class _ControlFactory(AgentFactory):
    """One of the SlotDiT pipeline's agents, by its checkpoint-index name."""

    options = tuple(f.name for f in fields(ExperimentalConfig))

    def __init__(self, name: str, ground_truth: bool, description: str) -> None:
        self.name, self.ground_truth, self.description = name, ground_truth, description

    def __call__(self, env, seed: int, **options: Any):
        return _build(self.name, env, seed, options, self.ground_truth)

    def observation_size(self, task: TaskSpec):
        return _size_for(self.name, task)

    def observation_framing(self, task: TaskSpec) -> str | None:
        return _framing_for(self.name, task)

    def provenance(self, task: TaskSpec) -> dict[str, Any]:
        return _provenance(self.name, task)

    def set_threads(self, n: int) -> None:
        """torch's intra-op threads: results then do not depend on how many workers ran."""
        torch.set_num_threads(n)


make_slotdit_agent = _ControlFactory(
    "slotdit", False,
    "image slots of the shipped slot model, SlotDiT on them, the IDM")
make_slotdit_state_agent = _ControlFactory(
    "slotdit-state", False,
    "the SlotDiT pipeline on privileged state slots")
make_gt_slots_agent = _ControlFactory(
    "gt-slots", True,
    "the oracle's true future image slots instead of SlotDiT, then the IDM (the upper bound)")
make_gt_slots_state_agent = _ControlFactory(
    "gt-slots-state", True,
    "the oracle's true future state slots instead of SlotDiT, then the IDM")
make_slotdit_readout_agent = _ControlFactory(
    "slotdit-readout", False,
    "image slots read out to object states, then the state SlotDiT and IDM")
make_gt_slots_readout_agent = _ControlFactory(
    "gt-slots-readout", True,
    "image slots read out to object states, the oracle's future instead of SlotDiT")
