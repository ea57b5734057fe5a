"""Headless rendering of observation cameras and ground-truth segmentation.

``sandbox`` picks the OpenGL backend (EGL, else OSMesa) at import; this module then wraps one
``mujoco.Renderer`` per (height, width). Observation frames are rendered with shadows and
reflections off (and the scene compiled with ``offsamples=0``): on llvmpipe that is ~20x faster
than MuJoCo's defaults. Keep one Renderer stack per process.

A frame whose aspect differs from the camera's own (e.g. 224x224 from LanguageTable's 320x180
camera) can be framed two ways: ``crop`` renders at the requested aspect with the camera's
vertical FOV, which keeps the centre and cuts the sides; ``squash`` renders the camera's full
view at its own aspect and resizes it to the requested size, as datasets resize the original's
frames. ``FRAMINGS`` names them; the env chooses (``source`` size here).
"""

from __future__ import annotations

import os
from collections.abc import Iterable

import sandbox  # noqa: F401  (chooses MUJOCO_GL before mujoco loads)
from sandbox import gl_backend

import cv2
import mujoco
import numpy as np

from sandbox.framing import (DEFAULT_FRAMING, FRAMINGS, LEGACY_FRAMING,  # noqa: F401
                             check_framing_name, source_size)

# Mask label of the robot (arm and tool) in object label images; objects take 1..n.
ROBOT_LABEL = 255

_OBS_FLAGS_OFF = (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                  mujoco.mjtRndFlag.mjRND_SKYBOX)


class Renderer:
    """RGB and segmentation images of named cameras at one output size.

    With ``source`` (height, width) the camera renders at that size and every image is resized
    to the output size (area averaging for colour, nearest neighbour for ids and labels).
    """

    def __init__(self, model: mujoco.MjModel, height: int, width: int,
                 source: tuple[int, int] | None = None) -> None:
        if height <= 0 or width <= 0:
            raise ValueError(f"image size must be positive, got {height}x{width}")
        self.model = model
        self.height, self.width = height, width
        self.source = None if source is None or tuple(source) == (height, width) else (
            int(source[0]), int(source[1]))
        rh, rw = self.source or (height, width)
        if rh <= 0 or rw <= 0:
            raise ValueError(f"source size must be positive, got {rh}x{rw}")
        if rh > model.vis.global_.offheight or rw > model.vis.global_.offwidth:
            raise ValueError(
                f"image {rh}x{rw} exceeds the model's offscreen buffer "
                f"{model.vis.global_.offheight}x{model.vis.global_.offwidth}"
            )
        try:
            self._renderer = mujoco.Renderer(model, height=rh, width=rw)
        except mujoco.FatalError as err:
            hint = (" mujoco was imported before sandbox, so it could not use the headless "
                    "backend: import sandbox first or set MUJOCO_GL=egl."
                    if gl_backend.MUJOCO_IMPORTED_FIRST else "")
            raise gl_backend.RenderBackendError(
                f"cannot create an OpenGL context with MUJOCO_GL="
                f"{os.environ.get('MUJOCO_GL')!r}: {err}.{hint}") from err
        self._option = mujoco.MjvOption()
        mujoco.mjv_defaultOption(self._option)
        self._option.sitegroup[:] = 0  # sites are markers for code, not for cameras

    def upload(self, meshes: Iterable[int] = (), textures: Iterable[int] = ()) -> None:
        """Send ``meshes`` and ``textures`` of the model to the GPU again after their data
        changed in the model (the context holds copies made when it was created)."""
        meshes, textures = list(meshes), list(textures)
        if not (meshes or textures):
            return
        context = self._renderer._mjr_context     # mujoco.Renderer keeps no public handle
        self._renderer._gl_context.make_current()
        for mesh in meshes:
            mujoco.mjr_uploadMesh(self.model, context, int(mesh))
        for tex in textures:
            mujoco.mjr_uploadTexture(self.model, context, int(tex))

    def _update(self, data: mujoco.MjData, camera: str | int) -> None:
        if isinstance(camera, str) and mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera
        ) < 0:
            names = [self.model.camera(i).name for i in range(self.model.ncam)]
            raise ValueError(f"unknown camera {camera!r}; valid cameras: {', '.join(names)}")
        self._renderer.update_scene(data, camera=camera, scene_option=self._option)
        for flag in _OBS_FLAGS_OFF:
            self._renderer.scene.flags[flag] = False

    def rgb(self, data: mujoco.MjData, camera: str | int) -> np.ndarray:
        """(H, W, 3) uint8, row 0 at the top of the image."""
        self._update(data, camera)
        rgb = self._renderer.render()
        if self.source is None:
            return rgb
        return cv2.resize(rgb, (self.width, self.height), interpolation=cv2.INTER_AREA)

    def geom_ids(self, data: mujoco.MjData, camera: str | int) -> np.ndarray:
        """(H, W) int32 geom id under each pixel, -1 where no geom is seen."""
        self._renderer.enable_segmentation_rendering()
        try:
            self._update(data, camera)
            seg = self._renderer.render()
        finally:
            self._renderer.disable_segmentation_rendering()
        ids = seg[..., 0].astype(np.int32)
        ids[seg[..., 1] != int(mujoco.mjtObj.mjOBJ_GEOM)] = -1
        if self.source is None:
            return ids
        return cv2.resize(ids, (self.width, self.height), interpolation=cv2.INTER_NEAREST)

    def object_masks(self, data: mujoco.MjData, camera: str | int,
                     objects: dict[str, np.ndarray],
                     robot: np.ndarray | None = None) -> np.ndarray:
        """(H, W) int32 labels: 0 background, i+1 where object i's geoms are seen, and
        ``ROBOT_LABEL`` where the robot's geoms (``robot``, arm and tool) are.

        ``objects`` maps an object name to its geom ids, in label order.
        """
        if len(objects) >= ROBOT_LABEL:
            raise ValueError(f"{len(objects)} objects do not fit below the robot label {ROBOT_LABEL}")
        ids = self.geom_ids(data, camera)
        lut = np.zeros(self.model.ngeom + 1, dtype=np.int32)
        if robot is not None and len(robot):
            lut[np.asarray(robot, dtype=int) + 1] = ROBOT_LABEL
        for label, geoms in enumerate(objects.values(), start=1):
            lut[np.asarray(geoms, dtype=int) + 1] = label
        return lut[ids + 1]

    def close(self) -> None:
        self._renderer.close()


