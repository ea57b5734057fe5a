"""The Gymnasium environment that runs any ``sandbox.task.Task``.

``reset(seed=s)`` rebuilds the episode from a fresh ``MjData`` and a generator seeded with
``s`` only, so the same seed gives the same scene whatever ran before (in any process).
Without a seed, episodes continue one rng stream seeded at the first reset.
"""

from __future__ import annotations

import numbers
import string
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from sandbox.perturb import Perturber
from sandbox.perturb.perturber import edit_spec
from sandbox.render import DEFAULT_FRAMING, Renderer, check_framing_name, source_size
from sandbox.task import Task

INSTRUCTION_MAX_CHARS = 512
MAX_IMAGE_SIDE = 4096   # per side of obs["rgb"] and render() frames; sets the offscreen buffer
REAL_KINDS = "fiu"      # numpy dtype kinds of an action: float, signed and unsigned integer


def check_image_size(size: Any, what: str) -> tuple[int, int]:
    """``size`` as (height, width) ints; ``ValueError`` naming ``what`` and the valid range
    unless it is two whole positive numbers of at most ``MAX_IMAGE_SIDE`` (no bools)."""
    valid = (f"{what} must be (height, width): two whole numbers from 1 to {MAX_IMAGE_SIDE}, "
             f"got {size!r}")
    try:
        sides = tuple(size)
    except TypeError:
        raise ValueError(valid) from None
    if len(sides) != 2:
        raise ValueError(valid)
    for side in sides:
        if isinstance(side, (bool, np.bool_)) or not isinstance(side, numbers.Real):
            raise ValueError(valid)
        if not float(side).is_integer() or not 1 <= side <= MAX_IMAGE_SIDE:
            raise ValueError(valid)
    return int(sides[0]), int(sides[1])


def _describe(action: Any) -> str:
    if isinstance(action, np.ndarray):
        return f"an array of shape {action.shape} and dtype {action.dtype}"
    text = repr(action)
    return f"{type(action).__name__} {text[:80]}{'...' if len(text) > 80 else ''}"


def check_action(action: Any, space: gym.spaces.Space) -> None:
    """Refuse an action that is not a real vector of a ``Box`` space's shape (as Gymnasium's
    ``Box.contains`` would, but integers are taken and out-of-range values are left to the
    controller, which clips them): no (1, N) or (N, 1) arrays, no bool, complex, string or
    object dtypes. Other spaces are left to the controller."""
    if not isinstance(space, gym.spaces.Box):
        return
    n = int(np.prod(space.shape))
    expected = (f"action must be a real vector of shape {space.shape} (a float32 or float64 "
                f"array, or a list or tuple of {n} numbers), got {_describe(action)}")
    try:
        array = np.asarray(action)
    except (TypeError, ValueError):     # e.g. ragged nested lists
        raise ValueError(expected) from None
    if array.dtype.kind not in REAL_KINDS or array.shape != space.shape:
        raise ValueError(expected)


class TabletopEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: Task, render_mode: str | None = None,
                 image_size: tuple[int, int] | None = (180, 320),
                 render_size: tuple[int, int] | None = None,
                 camera: str | None = None, max_episode_steps: int = 200,
                 framing: str = DEFAULT_FRAMING,
                 perturb: Mapping[str, int] | None = None) -> None:
        """
        Args:
          task: what to build, reset and judge.
          render_mode: ``"rgb_array"`` for ``render()`` frames, or None.
          image_size: (height, width) of ``obs["rgb"]``, whole numbers from 1 to
            ``MAX_IMAGE_SIDE``; None leaves the image out (faster).
          render_size: (height, width) of ``render()`` frames, in the same range; defaults to
            ``image_size``.
          camera: camera name for both; defaults to the task's observation camera.
          max_episode_steps: truncation limit.
          framing: for frames of the task camera at another aspect than its own
            (``task.camera_size``): ``"squash"`` resizes the camera's full view, ``"crop"``
            keeps the vertical FOV and cuts the sides (``sandbox.render``).
          perturb: {factor: level 0-3} of ``sandbox.perturb.FACTORS`` (e.g.
            ``{"lighting": 2}``), drawn per episode from its seed; level 0 changes nothing.
        """
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode {render_mode!r} is not supported; valid: None, 'rgb_array'"
            )
        if max_episode_steps <= 0:
            raise ValueError(f"max_episode_steps must be positive, got {max_episode_steps}")
        self.task = task
        self.framing = check_framing_name(framing)
        self.camera = camera or task.camera
        self.render_mode = render_mode
        self.image_size = (None if image_size is None
                           else check_image_size(image_size, "image_size"))
        self.render_size = (check_image_size(render_size, "render_size")
                            if render_size is not None else (self.image_size or (180, 320)))
        sizes = [s for s in (self.image_size, self.render_size) if s is not None]
        sizes += [s for s in map(self._source, sizes) if s is not None]
        buffer = (max(640, *(s[0] for s in sizes)), max(640, *(s[1] for s in sizes)))
        self.spec_mj = task.build(buffer)
        edit_spec(perturb, task, self.spec_mj)   # what perturbations add (none at level 0)
        self.model = self.spec_mj.compile()
        self.data = mujoco.MjData(self.model)
        self.controller = task.bind(self.model)
        self.perturber = Perturber(perturb, task, self.model, self.controller, self.camera)
        self.perturb = dict(self.perturber.levels)   # the factors above level 0
        self.max_episode_steps = int(max_episode_steps)
        self.metadata = {**self.metadata, "render_fps": int(task.control_hz)}
        self.action_space = self.controller.action_space
        spaces = dict(task.observation_spaces())
        spaces["instruction"] = gym.spaces.Text(INSTRUCTION_MAX_CHARS, charset=string.printable)
        if self.image_size is not None:
            spaces["rgb"] = gym.spaces.Box(0, 255, (*self.image_size, 3), dtype=np.uint8)
        self.observation_space = gym.spaces.Dict(spaces)
        self._renderers: dict[tuple[int, int], Renderer] = {}
        self._rng: np.random.Generator | None = None
        self.episode_seed: int | None = None  # the seed of the last reset (None: unseeded)
        self.elapsed_steps = 0
        self.record_frames = False  # set True to collect every frame of long motions
        self.record_extras = False  # with record_frames: also masks and object states per frame
        self._frames: list[np.ndarray] = []
        self._extras: list[dict[str, Any]] = []

    # -- rendering -------------------------------------------------------------------------
    def _source(self, size: tuple[int, int], camera: str | None = None) -> tuple[int, int] | None:
        """The render size behind a ``size`` frame of ``camera`` (None: render ``size``)."""
        if (camera or self.camera) != self.task.camera:
            return None
        return source_size(size, getattr(self.task, "camera_size", None), self.framing)

    def renderer(self, size: tuple[int, int], camera: str | None = None) -> Renderer:
        key = (tuple(size), self._source(size, camera))
        if key not in self._renderers:
            self._renderers[key] = Renderer(self.model, *key[0], source=key[1])
        return self._renderers[key]

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        return self._camera_image(self.render_size)

    def _camera_image(self, size: tuple[int, int]) -> np.ndarray:
        rgb = self.renderer(size).rgb(self.data, self.camera)
        return self.perturber.image(rgb) if self.perturber.image_factors else rgb

    @property
    def video_fps(self) -> float:
        """Frames per second of simulated time in recorded videos (real-time playback)."""
        return float(getattr(self.controller, "frame_hz", None) or self.task.control_hz)

    def take_frames(self) -> list[np.ndarray]:
        """Frames recorded since the last call (with ``record_frames`` and ``rgb_array``): the
        frame after reset, then for each step any frames its motion produced and the frame
        after it."""
        frames, self._frames = self._frames, []
        return frames

    def take_extras(self) -> list[dict[str, Any]]:
        """With ``record_extras``: per recorded frame, ``labels`` (object masks at the frame
        size), ``objects`` (label order), ``obs`` (the task's non-image observation), and
        ``during_step`` (True for frames taken inside a motion, False after reset or a step)."""
        extras, self._extras = self._extras, []
        return extras

    def _record(self, during_step: bool = True) -> None:
        self._frames.append(self.render())
        if self.record_extras:
            labels, names = self.segmentation()
            self._extras.append({"labels": labels.astype(np.uint8), "objects": names,
                                 "obs": self.task.observation(self.model, self.data),
                                 "during_step": during_step})

    def record_current_frame(self) -> None:
        """Record the scene as it is now, as a frame after a step (a recording that begins
        mid-episode starts with it)."""
        if self._recording:
            self._record(during_step=False)

    @property
    def _recording(self) -> bool:
        return self.record_frames and self.render_mode == "rgb_array"

    def segmentation(self, size: tuple[int, int] | None = None,
                     camera: str | None = None) -> tuple[np.ndarray, list[str]]:
        """Per-object label image (0 = background, i+1 = ``names[i]``, ``ROBOT_LABEL`` = the
        robot's arm and tool) and the names."""
        objects = self.task.objects(self.model)
        labels = self.renderer(size or self.render_size, camera).object_masks(
            self.data, camera or self.camera, objects, self.task.robot_geoms(self.model)
        )
        return labels, list(objects)

    # -- episode ---------------------------------------------------------------------------
    def _observation(self) -> dict[str, Any]:
        obs = self.task.observation(self.model, self.data)
        obs["instruction"] = self.task.instruction
        if self.image_size is not None:
            obs["rgb"] = self._camera_image(self.image_size)
        return obs

    def _info(self, success: bool) -> dict[str, Any]:
        info = {"success": success, "is_success": success, "steps": self.elapsed_steps,
                **self.task.info()}
        if self.perturber.active:
            info["perturbation"] = self.perturber.record
        distance = self.task.goal_distance(self.model, self.data)
        if distance is not None:
            info["goal_distance"] = distance
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        self.episode_seed = None if seed is None else int(seed)
        mujoco.mj_resetData(self.model, self.data)
        if self.perturber.active:
            self.perturber.restore(self.model)
        self.task.reset(self.model, self.data, self._rng)
        if self.perturber.active:   # after the task placed its objects: the same scene
            self.perturber.start_episode(self.model, self.data, self.episode_seed)
            for renderer in self._renderers.values():   # meshes and textures it changed
                renderer.upload(**self.perturber.uploads)
        self.elapsed_steps = 0
        self._frames, self._extras = [], []
        if self._recording:
            self._record(during_step=False)
        return self._observation(), self._info(self.task.success(self.model, self.data))

    def step(self, action):
        if self._rng is None:
            raise RuntimeError("call reset() before step()")
        check_action(action, self.action_space)
        if self.perturber.action_factors:
            action = self.perturber.action(action)
        self.controller.step(self.model, self.data, action,
                             on_frame=self._record if self._recording else None)
        self.elapsed_steps += 1
        if self._recording:
            self._record(during_step=False)
        success = self.task.success(self.model, self.data)
        reward = self.task.step_reward(self.model, self.data)
        limit = self.task.step_limit()
        limit = self.max_episode_steps if limit is None else min(limit, self.max_episode_steps)
        truncated = (not success) and self.elapsed_steps >= limit
        return self._observation(), reward, success, truncated, self._info(success)

    # -- state -----------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Physics (all that integration reads: state, controls, warm start) and controller
        state now; ``restore`` on an env reset with the same seed (so the task's sampled goal
        is the same) puts it in exactly this state."""
        size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION)
        physics = np.empty(size)
        mujoco.mj_getState(self.model, self.data, physics, mujoco.mjtState.mjSTATE_INTEGRATION)
        snap = getattr(self.controller, "snapshot", None)
        if snap is None:
            raise NotImplementedError(f"the {type(self.controller).__name__} cannot snapshot "
                                      f"its state")
        return {"physics": physics, "controller": snap(), "elapsed_steps": self.elapsed_steps,
                "seed": self.episode_seed}

    def restore(self, snap: dict[str, Any]) -> None:
        if snap["seed"] != self.episode_seed:
            raise ValueError(f"snapshot of the episode with seed {snap['seed']} cannot be "
                             f"restored into the episode with seed {self.episode_seed}")
        mujoco.mj_setState(self.model, self.data, snap["physics"],
                           mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(self.model, self.data)
        self.controller.restore(snap["controller"])
        self.elapsed_steps = int(snap["elapsed_steps"])

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()
