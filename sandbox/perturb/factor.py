"""Perturbation factors: named, seeded changes of what the camera sees and how the world
behaves, each at levels 0 (none) to 3 (strong).

A factor acts at one of three places, each its own small base class:

- ``SceneFactor``: the compiled model's parameters at reset (camera, lights, colours,
  textures, sizes, friction, mass), after the task has placed the episode's objects; one that
  needs something the scene lacks (a distractor, a texture) adds it to the spec before the
  env compiles it, and only at a level above 0;
- ``ImageFactor``: every camera image the env returns (observations and rendered frames);
- ``ActionFactor``: every action on its way to the controller (noise, latency, offset).

What a factor draws comes from ``factor_rng(seed, name)``: the episode's seed and the factor's
name alone, never the task's generator, so a perturbed episode has the same scene and
instruction as the unperturbed episode of that seed (the success of the two can be compared
episode by episode), and level 0 changes nothing at all.
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import gymnasium as gym
    import mujoco

    from sandbox.task import Task

LEVELS = (0, 1, 2, 3)
DERIVED_FIELDS = ("body_invweight0", "dof_invweight0", "body_subtreemass", "dof_M0",
                  "dof_length", "actuator_acc0", "cam_poscom0", "light_poscom0")
"""The model's constants ``mj_setConst`` derives from masses, inertias and sizes."""
STREAM = 0x0D15EA5E   # the perturbations' own seed stream, apart from the task's


class PerturbationError(ValueError):
    """An unknown factor or level, or a factor that does not apply to the task."""


@dataclass(frozen=True)
class FactorDoc:
    """What a factor changes, at each level, and which of the task's rules it can touch."""

    kind: str                           # "vision", "physics" or "control"
    changes: str
    levels: tuple[str, str, str]        # levels 1, 2, 3 in words
    rules: str = "none: the success rules and thresholds stay the original's"


def factor_rng(seed: int, name: str) -> np.random.Generator:
    """The generator of factor ``name`` in the episode of ``seed``."""
    words = np.frombuffer(hashlib.sha256(name.encode()).digest()[:8], dtype="<u4").tolist()
    return np.random.default_rng([int(seed), STREAM, *words])


def random_unit(rng: np.random.Generator, dims: int) -> np.ndarray:
    v = rng.normal(size=dims)
    return v / max(float(np.linalg.norm(v)), 1e-12)


class Factor(ABC):
    """A named change with a documented range per level."""

    name: str = ""
    doc: FactorDoc

    def applies_to(self, task: Task, model: mujoco.MjModel, controller: Any) -> str | None:
        """None where the factor applies to ``task`` (its compiled model and controller),
        else why not."""
        return None


@dataclass
class Scene:
    """What a scene factor edits: the compiled model and the task's parts in it."""

    model: mujoco.MjModel
    data: mujoco.MjData           # the episode's state as the task placed it
    task: Task
    camera_id: int
    objects: dict[str, np.ndarray]   # the geom ids of each of the task's objects in play
    surface_geoms: np.ndarray     # board and table tops
    floor_materials: np.ndarray   # the floor's material ids
    meshes: set[int] = field(default_factory=set)     # changed: renderers upload them again
    textures: set[int] = field(default_factory=set)   # (``Renderer.upload``)


class SceneFactor(Factor):
    touches: tuple[str, ...] = ()
    """The model's parameters it may change (``perturber.RESTORED_FIELDS``, ``headlight``)."""
    refresh_constants: bool = False
    """Whether the model's derived constants must follow (``mj_setConst``: masses do)."""

    def edit_spec(self, spec: mujoco.MjSpec, task: Task, level: int) -> None:
        """Add what the factor needs to the scene before it is compiled (called only at a
        level above 0; the default adds nothing)."""

    @abstractmethod
    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        """Edit ``scene.model`` for this episode; returns what was drawn (JSON-ready)."""


class ImageFactor(Factor):
    @abstractmethod
    def apply(self, rgb: np.ndarray, level: int, rng: np.random.Generator) -> np.ndarray:
        """The (H, W, 3) uint8 image as the perturbed camera delivers it."""


class ActionFactor(Factor):
    @abstractmethod
    def start(self, level: int, rng: np.random.Generator, space: gym.spaces.Box,
              controller: Any) -> ActionFilter:
        """The episode's filter of actions (it may keep state, e.g. a delay line)."""


class ActionFilter(ABC):
    drawn: dict[str, Any]

    @abstractmethod
    def __call__(self, action: np.ndarray) -> np.ndarray: ...


def check_levels(levels: Mapping[str, int] | None,
                 factors: Mapping[str, Factor]) -> dict[str, int]:
    """``levels`` as {factor: level} with the zero levels left out; ``PerturbationError``
    naming the valid factors and levels for anything else."""
    out = {}
    for name, level in dict(levels or {}).items():
        if name not in factors:
            raise PerturbationError(f"unknown perturbation factor {name!r}; valid factors: "
                                    f"{', '.join(sorted(factors))}")
        if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or \
                int(level) not in LEVELS:
            raise PerturbationError(f"perturbation {name!r}: level must be one of "
                                    f"{', '.join(map(str, LEVELS))}, got {level!r}")
        if int(level):
            out[name] = int(level)
    return dict(sorted(out.items()))


def parse_levels(text: str) -> dict[str, int]:
    """``"lighting=2+camera_pose=1"`` (``,`` also separates) -> {"camera_pose": 1,
    "lighting": 2}, not yet checked against the factors."""
    out: dict[str, int] = {}
    for item in filter(None, (p.strip() for p in text.replace("+", ",").split(","))):
        name, sep, level = item.partition("=")
        if not sep or not level.strip().isdigit():
            raise PerturbationError(f"perturbation {item!r}: write FACTOR=LEVEL with a level "
                                    f"from {LEVELS[0]} to {LEVELS[-1]}, e.g. lighting=2")
        out[name.strip()] = int(level)
    return out


def levels_text(levels: Mapping[str, int]) -> str:
    """The inverse of ``parse_levels`` for checked levels, as task names carry them (sorted
    by factor, joined by ``+``: commas separate tasks on the command line)."""
    return "+".join(f"{k}={v}" for k, v in sorted(levels.items()))
