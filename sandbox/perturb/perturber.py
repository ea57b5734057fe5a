"""The perturbations of one env: checked against its task when the env is built, drawn afresh
at every reset from the episode's seed, applied to the model (before the first observation),
to every camera image and to every action.

With no factor above level 0 the perturber is inactive and the env runs exactly as without
one: nothing in the model, the images or the actions is touched, and no generator is drawn.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from sandbox.perturb.action import ACTION_FACTORS
from sandbox.perturb.factor import (
    STREAM,
    DERIVED_FIELDS,
    ActionFactor,
    Factor,
    ImageFactor,
    PerturbationError,
    Scene,
    SceneFactor,
    check_levels,
    factor_rng,
)
from sandbox.perturb.geometry import SCALED_FIELDS
from sandbox.perturb.image import IMAGE_FACTORS
from sandbox.perturb.objects import OBJECT_FACTORS
from sandbox.perturb.scene import SCENE_FACTORS

FACTORS: dict[str, Factor] = {f.name: f for f in (*SCENE_FACTORS, *OBJECT_FACTORS,
                                                  *IMAGE_FACTORS, *ACTION_FACTORS)}
"""Every factor by name, in the order they act (scene, image, action)."""

RESTORED_FIELDS = ("cam_pos", "cam_quat", "cam_fovy", "light_pos", "light_dir",
                   "light_diffuse", "light_ambient", "geom_rgba", "mat_rgba", "mat_texrepeat",
                   "tex_data", "geom_friction", "geom_priority", "geom_type", "body_pos",
                   "body_quat", "body_mass", *SCALED_FIELDS, *DERIVED_FIELDS)
"""The model's arrays the scene factors may change; those the chosen factors touch are put
back before every reset."""
HEADLIGHT_FIELDS = ("ambient", "diffuse", "specular")


def edit_spec(levels: Mapping[str, int] | None, task, spec: mujoco.MjSpec) -> None:
    """Add to ``spec`` (before the env compiles it) what the scene factors above level 0
    need; nothing at all when every level is 0."""
    for name, level in check_levels(levels, FACTORS).items():
        factor = FACTORS[name]
        if isinstance(factor, SceneFactor):
            factor.edit_spec(spec, task, level)


class Perturber:
    def __init__(self, levels: Mapping[str, int] | None, task, model: mujoco.MjModel,
                 controller: Any, camera: str) -> None:
        self.levels = check_levels(levels, FACTORS)
        self.active = bool(self.levels)
        self.task, self.controller = task, controller
        for name in self.levels:
            reason = FACTORS[name].applies_to(task, model, controller)
            if reason is not None:
                raise PerturbationError(f"perturbation {name!r} does not apply to task "
                                        f"{task.name!r}: {reason}")
        chosen = [FACTORS[n] for n in FACTORS if n in self.levels]
        self.scene = [f for f in chosen if isinstance(f, SceneFactor)]
        self.image_factors = [f for f in chosen if isinstance(f, ImageFactor)]
        self.action_factors = [f for f in chosen if isinstance(f, ActionFactor)]
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        # the parameters the chosen scene factors change (none for most envs)
        touched = {k for f in self.scene for k in f.touches}
        self._nominal = ({k: getattr(model, k).copy() for k in RESTORED_FIELDS if k in touched},
                         {k: np.array(getattr(model.vis.headlight, k)) for k in HEADLIGHT_FIELDS
                          if "headlight" in touched})
        self.uploads: dict[str, set[int]] = {"meshes": set(), "textures": set()}
        """The meshes and textures the factors have changed in any episode: the env's
        renderers upload them again after every reset (restored or drawn anew)."""
        self._unseeded = np.random.default_rng(STREAM)   # seeds for resets without a seed
        self._image_rngs: dict[str, np.random.Generator] = {}
        self._filters: list = []
        self.record: dict[str, Any] = {}

    def restore(self, model: mujoco.MjModel) -> None:
        """Put back the model's nominal parameters (before the task's reset)."""
        arrays, head = self._nominal
        for k, v in arrays.items():
            getattr(model, k)[...] = v
        for k, v in head.items():
            setattr(model.vis.headlight, k, v)

    def start_episode(self, model: mujoco.MjModel, data: mujoco.MjData,
                      seed: int | None) -> dict[str, Any]:
        """Draw and apply this episode's perturbations (after the task's reset); returns what
        was drawn, also kept as ``record``."""
        if seed is None:
            seed = int(self._unseeded.integers(2**32))
        drawn: dict[str, Any] = {}
        if self.scene:
            scene = Scene(model, data, self.task, self.camera_id, dict(self.task.objects(model)),
                          self.task.surface_geoms(model), self.task.floor_materials(model))
            for f in self.scene:
                drawn[f.name] = f.apply(scene, self.levels[f.name], factor_rng(seed, f.name))
            self.uploads["meshes"] |= scene.meshes
            self.uploads["textures"] |= scene.textures
            if any(f.refresh_constants for f in self.scene):
                _refresh_constants(model, data)
            mujoco.mj_forward(model, data)
        self._image_rngs = {f.name: factor_rng(seed, f.name) for f in self.image_factors}
        space = self.controller.action_space
        self._filters = [f.start(self.levels[f.name], factor_rng(seed, f.name), space,
                                 self.controller) for f in self.action_factors]
        for f, flt in zip(self.action_factors, self._filters):
            drawn[f.name] = flt.drawn
        self.record = {"levels": dict(self.levels), "seed": int(seed), "drawn": drawn}
        return self.record

    def image(self, rgb: np.ndarray) -> np.ndarray:
        for f in self.image_factors:
            rgb = f.apply(rgb, self.levels[f.name], self._image_rngs[f.name])
        return rgb

    def action(self, action: Any) -> np.ndarray:
        out = np.asarray(action, dtype=float).reshape(self.controller.action_space.shape)
        for flt in self._filters:
            out = flt(out)
        return out


def _refresh_constants(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Recompute the model's constants that depend on masses (``mj_setConst``), keeping the
    episode's state: mj_setConst uses ``data`` as scratch."""
    kind = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, kind))
    mujoco.mj_getState(model, data, state, kind)
    mujoco.mj_setConst(model, data)
    mujoco.mj_setState(model, data, state, kind)
