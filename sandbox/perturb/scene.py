"""Perturbation factors that edit the compiled model at reset: the camera's pose and field of
view, the lights, the board's colour and texture, the floor's look, the objects' shade,
friction and mass (their size and the distractors: ``objects``).

Each draws from its own generator (``factor.factor_rng``) after the task has placed the
episode's objects, so the scene and instruction are those of the unperturbed episode. The
env restores every parameter these factors touch before the next reset.
"""

from __future__ import annotations

from typing import Any

import cv2
import mujoco
import numpy as np

from sandbox.perturb.factor import DERIVED_FIELDS, FactorDoc, Scene, SceneFactor, random_unit
from sandbox.task import SURFACE_GEOMS


def _rotation_quat(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    half = 0.5 * angle_rad
    return np.array([np.cos(half), *(np.sin(half) * axis)])


def _rotate(vector: np.ndarray, quat: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(vector, float), quat)
    return out


def _log_uniform(rng: np.random.Generator, factor: float, size: int) -> np.ndarray:
    return np.exp(rng.uniform(-np.log(factor), np.log(factor), size=size))


class CameraPose(SceneFactor):
    name = "camera_pose"
    touches = ("cam_pos", "cam_quat")
    doc = FactorDoc("vision", "the observation camera's extrinsics: its position moved by a "
                    "random offset and its orientation turned about a random axis",
                    ("0.5-1 cm and 0.5-1 deg", "1.25-2.5 cm and 1.25-2.5 deg",
                     "2.5-5 cm and 2.5-5 deg"))
    SHIFT_M = (0.0, 0.01, 0.025, 0.05)
    TURN_DEG = (0.0, 1.0, 2.5, 5.0)

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        c, m = scene.camera_id, scene.model
        shift = random_unit(rng, 3) * self.SHIFT_M[level] * rng.uniform(0.5, 1.0)
        axis = random_unit(rng, 3)
        turn = np.deg2rad(self.TURN_DEG[level]) * rng.uniform(0.5, 1.0)
        m.cam_pos[c] += shift
        quat = np.zeros(4)
        mujoco.mju_mulQuat(quat, _rotation_quat(axis, turn), m.cam_quat[c].copy())
        m.cam_quat[c] = quat / np.linalg.norm(quat)
        return {"shift_m": shift.round(5).tolist(), "turn_deg": round(float(np.rad2deg(turn)), 4)}


class CameraFov(SceneFactor):
    name = "camera_fov"
    touches = ("cam_fovy",)
    doc = FactorDoc("vision", "the observation camera's vertical field of view, widened or "
                    "narrowed", ("2.5-5%", "5-10%", "10-20%"))
    SCALE = (0.0, 0.05, 0.10, 0.20)

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        change = rng.choice([-1.0, 1.0]) * self.SCALE[level] * rng.uniform(0.5, 1.0)
        scene.model.cam_fovy[scene.camera_id] *= 1.0 + change
        return {"fovy_change": round(float(change), 5),
                "fovy_deg": round(float(scene.model.cam_fovy[scene.camera_id]), 4)}


class Lighting(SceneFactor):
    name = "lighting"
    touches = ("light_dir", "light_diffuse", "light_ambient", "headlight")
    doc = FactorDoc("vision", "every light and the headlight: intensity scaled, colour "
                    "tinted per channel, directional lights tilted",
                    ("intensity x0.85-1.15, tint +-5%, tilt up to 10 deg",
                     "x0.7-1.3, +-10%, 20 deg", "x0.5-1.5, +-20%, 35 deg"))
    INTENSITY = (0.0, 0.15, 0.3, 0.5)
    TINT = (0.0, 0.05, 0.10, 0.20)
    TILT_DEG = (0.0, 10.0, 20.0, 35.0)

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        m = scene.model
        scale = 1.0 + rng.uniform(-1.0, 1.0) * self.INTENSITY[level]
        tint = 1.0 + rng.uniform(-1.0, 1.0, size=3) * self.TINT[level]
        gain = np.clip(scale * tint, 0.0, None)
        axis = random_unit(rng, 2)
        tilt = np.deg2rad(self.TILT_DEG[level]) * rng.uniform(0.0, 1.0)
        quat = _rotation_quat(np.array([*axis, 0.0]), tilt)
        for i in range(m.nlight):
            m.light_diffuse[i] = np.clip(m.light_diffuse[i] * gain, 0.0, 1.0)
            m.light_ambient[i] = np.clip(m.light_ambient[i] * gain, 0.0, 1.0)
            m.light_dir[i] = _rotate(m.light_dir[i], quat)
        head = m.vis.headlight
        head.diffuse = np.clip(np.asarray(head.diffuse) * gain, 0.0, 1.0)
        head.ambient = np.clip(np.asarray(head.ambient) * gain, 0.0, 1.0)
        return {"intensity": round(float(scale), 5), "tint": tint.round(5).tolist(),
                "tilt_deg": round(float(np.rad2deg(tilt)), 4)}


class SurfaceColor(SceneFactor):
    name = "board_color"
    touches = ("geom_rgba",)
    doc = FactorDoc("vision", "the colour of the board (LanguageTable) or table top (CLIPort), "
                    "each channel shifted", ("+-0.04", "+-0.10", "+-0.20 of full scale"))
    SPREAD = (0.0, 0.04, 0.10, 0.20)

    def applies_to(self, task, model, controller) -> str | None:
        return None if len(task.surface_geoms(model)) else "the scene has no board or table"

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        shift = self.SPREAD[level] * rng.uniform(-1.0, 1.0, size=3)
        for g in scene.surface_geoms:
            scene.model.geom_rgba[g, :3] = np.clip(scene.model.geom_rgba[g, :3] + shift, 0, 1)
        return {"rgb_shift": shift.round(5).tolist()}


class BoardTexture(SceneFactor):
    name = "board_texture"
    touches = ("tex_data",)
    doc = FactorDoc("vision", "the board (LanguageTable) or table top (CLIPort) given a seeded "
                    "grain of smooth blotches, elongated along a random direction, that darkens "
                    "its own colour in places (its hue kept; a texture is added to the scene, "
                    "white where the grain is 0, which renders exactly as without it)",
                    ("darkened by up to 10%", "up to 25%", "up to 45%"))
    DEPTH = (0.0, 0.10, 0.25, 0.45)
    SIZE = 256                          # texels a side
    TEXTURE = "perturb_board"

    def applies_to(self, task, model, controller) -> str | None:
        return None if len(task.surface_geoms(model)) else "the scene has no board or table"

    def edit_spec(self, spec: mujoco.MjSpec, task, level: int) -> None:
        surfaces = [g for g in (spec.geom(n) for n in SURFACE_GEOMS) if g is not None]
        if not surfaces:
            return
        spec.add_texture(name=self.TEXTURE, type=mujoco.mjtTexture.mjTEXTURE_2D,
                         width=self.SIZE, height=self.SIZE, nchannel=3,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT, rgb1=[1, 1, 1],
                         rgb2=[1, 1, 1])
        material = spec.add_material(name=self.TEXTURE)
        material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = self.TEXTURE
        for geom in surfaces:   # the geom's own rgba still sets the colour: it multiplies
            geom.material = self.TEXTURE

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        m = scene.model
        tex = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, self.TEXTURE)
        grain, drawn = _grain(rng, self.SIZE)
        texels = np.round(255 * (1.0 - self.DEPTH[level] * grain)).astype(np.uint8)
        adr, n = int(m.tex_adr[tex]), self.SIZE * self.SIZE
        m.tex_data[adr:adr + 3 * n] = np.repeat(texels.reshape(-1), 3)
        scene.textures.add(tex)
        return drawn


def _grain(rng: np.random.Generator, size: int) -> tuple[np.ndarray, dict[str, Any]]:
    """(size, size) values in [0, 1]: a few octaves of smooth noise, stretched along a
    random direction (as wood or worn paint), with what was drawn."""
    cells = int(rng.integers(3, 9))
    stretch = float(rng.uniform(1.0, 4.0))
    angle = float(rng.uniform(0.0, 180.0))
    field = np.zeros((size, size))
    for octave in range(4):
        n = cells * 2 ** octave
        coarse = rng.random((max(2, int(n / stretch)), n))
        field += cv2.resize(coarse, (size, size), interpolation=cv2.INTER_CUBIC) / 2 ** octave
    turn = cv2.getRotationMatrix2D((size / 2, size / 2), angle, 1.0)
    field = cv2.warpAffine(field, turn, (size, size), borderMode=cv2.BORDER_REFLECT)
    field = (field - field.min()) / max(float(np.ptp(field)), 1e-12)
    return field, {"cells": cells, "stretch": round(stretch, 4), "angle_deg": round(angle, 3)}


class FloorTexture(SceneFactor):
    name = "floor_texture"
    touches = ("mat_rgba", "mat_texrepeat")
    doc = FactorDoc("vision", "the floor's checker texture: tinted darker per channel and its "
                    "tiles scaled", ("tint up to -10%, tiles x0.8-1.25",
                                     "-25%, x0.6-1.67", "-45%, x0.4-2.5"))
    TINT = (0.0, 0.10, 0.25, 0.45)
    TILES = (1.0, 1.25, 1.67, 2.5)

    def applies_to(self, task, model, controller) -> str | None:
        return None if len(task.floor_materials(model)) else "the floor has no material"

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        tint = 1.0 - self.TINT[level] * rng.uniform(0.0, 1.0, size=3)
        tiles = float(_log_uniform(rng, self.TILES[level], 1)[0])
        for mat in scene.floor_materials:
            scene.model.mat_rgba[mat, :3] *= tint
            scene.model.mat_texrepeat[mat] *= tiles
        return {"tint": tint.round(5).tolist(), "tiles": round(tiles, 5)}


class ObjectShade(SceneFactor):
    name = "block_shade"
    touches = ("geom_rgba", "mat_rgba")
    doc = FactorDoc("vision", "each object's colour shaded within its named colour (every "
                    "channel shifted a little; objects sharing a material share the shade)",
                    ("+-0.03", "+-0.06", "+-0.10 of full scale"),
                    rules="none: instructions keep naming the colour the object was given")
    SPREAD = (0.0, 0.03, 0.06, 0.10)

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        m, done, spread = scene.model, set(), self.SPREAD[level]
        for geoms in scene.objects.values():
            shift = spread * rng.uniform(-1.0, 1.0, size=3)   # one shade per object
            for g in geoms:
                mat = int(m.geom_matid[g])
                if mat < 0:
                    m.geom_rgba[g, :3] = np.clip(m.geom_rgba[g, :3] + shift, 0.0, 1.0)
                elif mat not in done:
                    done.add(mat)
                    m.mat_rgba[mat, :3] = np.clip(m.mat_rgba[mat, :3] + shift, 0.0, 1.0)
        return {"objects": len(scene.objects), "materials": len(done)}


class ObjectFriction(SceneFactor):
    name = "block_friction"
    touches = ("geom_friction", "geom_priority")
    doc = FactorDoc("physics", "each object's sliding friction against everything it touches "
                    "(the floor, the pusher, other objects), scaled log-uniformly from what it "
                    "is today (MuJoCo takes the larger of two geoms' frictions; the objects "
                    "are given priority so that theirs holds). CLIPort's suction lifts its "
                    "blocks, so there it matters only where a block slides",
                    ("x1/1.25-1.25", "x1/1.6-1.6", "x1/2.2-2.2"))
    FACTOR = (1.0, 1.25, 1.6, 2.2)

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        m = scene.model
        scale = _log_uniform(rng, self.FACTOR[level], len(scene.objects))
        # today's friction of an object on the floor: the larger of the two
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        ground = float(m.geom_friction[floor, 0]) if floor >= 0 else 0.0
        top = int(m.geom_priority.max()) + 1
        for geoms, k in zip(scene.objects.values(), scale):
            m.geom_friction[geoms, 0] = np.maximum(m.geom_friction[geoms, 0], ground) * k
            m.geom_priority[geoms] = top
        return {"scale": dict(zip(scene.objects, scale.round(5).tolist()))}


class ObjectMass(SceneFactor):
    name = "block_mass"
    refresh_constants = True
    touches = ("body_mass", "body_inertia", *DERIVED_FIELDS)
    doc = FactorDoc("physics", "each object's mass (and inertia, alike), scaled "
                    "log-uniformly", ("x1/1.5-1.5", "x1/2.5-2.5", "x1/4-4"))
    FACTOR = (1.0, 1.5, 2.5, 4.0)

    def apply(self, scene: Scene, level: int, rng: np.random.Generator) -> dict[str, Any]:
        scale = _log_uniform(rng, self.FACTOR[level], len(scene.objects))
        for geoms, k in zip(scene.objects.values(), scale):
            for body in np.unique(scene.model.geom_bodyid[geoms]):
                scene.model.body_mass[body] *= k
                scene.model.body_inertia[body] *= k
        return {"scale": dict(zip(scene.objects, scale.round(5).tolist()))}


SCENE_FACTORS = (CameraPose(), CameraFov(), Lighting(), SurfaceColor(), BoardTexture(),
                 FloorTexture(), ObjectShade(), ObjectFriction(), ObjectMass())
