"""The factors that change the objects and the board's surface (``block_size``,
``distractors``, ``board_texture``) on the real envs: resizing in place is compiling at that
size, resized blocks stay clear of each other and on the board, distractors are seen but never
touch anything and stay background in the masks, and the board's texture renders as the
untextured board where its grain is 0."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import sandbox  # noqa: F401  (GL backend before mujoco renders)
from sandbox.perturb.geometry import footprint, geom_points, overlap, scale_geometry
from sandbox.perturb.objects import BlockSize, Distractors
from sandbox.registry import get_task

SEEDS = range(6)


def _env(task: str, perturb=None, size=(90, 160)):
    return get_task(task).make_env(render_mode="rgb_array", image_size=size, perturb=perturb)


def _float_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    return {k: getattr(model, k) for k in dir(model) if not k.startswith("_")
            and isinstance(getattr(model, k), np.ndarray) and getattr(model, k).dtype.kind == "f"}


@pytest.mark.parametrize(("task", "geom", "scale"), [("lt-block8-b2b", "block_blue_cube", 1.3),
                                                     ("lt-block4-b2b", "block_red_moon", 0.75),
                                                     ("cliport-seen", "block_target_0", 1.2)])
def test_resizing_in_place_gives_the_model_compiled_at_that_size(task, geom, scale):
    env = _env(task, size=None).unwrapped
    model, spec = env.model, env.spec_mj.copy()
    g = model.geom(geom).id
    mesh = int(model.geom_dataid[g]) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH else -1
    others = [o for o in range(model.ngeom) if o != g and mesh >= 0
              and int(model.geom_dataid[o]) == mesh]
    if mesh >= 0:       # the compiled reference scales the mesh (with every geom using it)
        spec.mesh(model.mesh(mesh).name).scale = np.asarray(spec.mesh(model.mesh(mesh).name)
                                                            .scale) * scale
    else:
        s = spec.geom(geom)
        s.size, s.pos = np.asarray(s.size) * scale, np.asarray(s.pos) * scale
    compiled = spec.compile()
    scale_geometry(model, np.array([g]), scale, [mesh] if mesh >= 0 else [])
    for o in others:
        scale_geometry(model, np.array([o]), scale)
    mujoco.mj_setConst(model, env.data)
    ours, theirs = _float_arrays(model), _float_arrays(compiled)
    differ = [k for k in ours if ours[k].shape == theirs[k].shape
              and not np.allclose(ours[k], theirs[k], rtol=1e-6, atol=1e-9)]
    assert not differ, differ
    assert any(not np.allclose(ours[k], _float_arrays(_env(task, size=None).unwrapped.model)[k])
               for k in ("geom_size", "body_inertia"))


@pytest.mark.parametrize("task", ["lt-block8-b2b", "cliport-seen"])
def test_resized_blocks_stay_clear_of_every_object_and_rest_on_the_board(task):
    plain, sized = _env(task, size=None).unwrapped, _env(task, {"block_size": 3}, size=None)
    u = sized.unwrapped
    scales = []
    for seed in SEEDS:
        plain.reset(seed=seed)
        _, info = sized.reset(seed=seed)
        drawn = info["perturbation"]["drawn"]["block_size"]["scale"]
        scales += drawn.values()
        assert set(drawn) == set(u.task.resizable_objects(u.model))
        objects = u.task.objects(u.model)
        outlines = {n: footprint(u.model, u.data, g) for n, g in objects.items()}
        for i, a in enumerate(outlines):
            for b in list(outlines)[i + 1:]:
                grown = drawn.get(a, 1.0) > 1.0 or drawn.get(b, 1.0) > 1.0
                if grown:   # a grown block keeps the spawn's 2 mm from every object
                    assert not overlap(outlines[a], outlines[b], 0.0019), (seed, a, b)
        for name, geoms in objects.items():   # the lowest point stays where it was
            low = min(geom_points(u.model, u.data, int(g))[:, 2].min() for g in geoms)
            ref = min(geom_points(plain.model, plain.data, int(g))[:, 2].min()
                      for g in plain.task.objects(plain.model)[name])
            assert abs(low - ref) < 1e-3, (seed, name, low, ref)
        object_geoms = np.concatenate(list(objects.values()))
        for c in u.data.contact[:u.data.ncon]:     # and no two objects interpenetrate
            if np.isin(c.geom, object_geoms).all():
                assert c.dist > -1e-3, (seed, c.geom, c.dist)
    low, high = 1 / BlockSize.FACTOR[3] - 1e-9, BlockSize.FACTOR[3] + 1e-9
    assert all(low <= s <= high for s in scales)
    assert min(scales) < 0.95 and max(scales) > 1.05      # both ways over six episodes


def test_distractors_are_seen_placed_clear_touch_nothing_and_are_background_in_masks():
    plain = _env("lt-block4-b2b")
    env = _env("lt-block4-b2b", {"distractors": 3})
    u = env.unwrapped
    ids = [u.model.geom(f"{Distractors.PREFIX}{i}").id for i in range(Distractors.COUNT[3])]
    rng = np.random.default_rng(0)
    for seed in SEEDS:
        ref_obs, _ = plain.reset(seed=seed)
        obs, info = env.reset(seed=seed)
        placed = info["perturbation"]["drawn"]["distractors"]["objects"]
        assert len(placed) == 4 and sum(p["placed"] for p in placed) >= 3
        assert not np.array_equal(obs["rgb"], ref_obs["rgb"])
        objects = [footprint(u.model, u.data, g) for g in u.task.objects(u.model).values()]
        for g, p in zip(ids, placed):
            if p["placed"]:
                assert not any(overlap(footprint(u.model, u.data, [g]), o, 0.0) for o in objects)
        seen = u.renderer((90, 160)).geom_ids(u.data, u.camera)
        labels, _ = u.segmentation((90, 160))
        assert np.isin(seen, ids).any()                      # the camera sees them
        assert (labels[np.isin(seen, ids)] == 0).all()       # as background
        for _ in range(10):
            action = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
            obs, *_ = env.step(action)
            ref_obs, *_ = plain.step(action)
            contacts = u.data.contact.geom[:u.data.ncon]
            assert not np.isin(contacts, ids).any()          # they never touch anything
        np.testing.assert_array_equal(obs["state"]["red_moon"]["position"],
                                      ref_obs["state"]["red_moon"]["position"])


def test_the_board_texture_renders_as_the_plain_board_where_its_grain_is_zero():
    plain = _env("lt-block4-b2b")
    env = _env("lt-block4-b2b", {"board_texture": 3})
    u = env.unwrapped
    ref_obs, _ = plain.reset(seed=3)
    obs, _ = env.reset(seed=3)
    assert not np.array_equal(obs["rgb"], ref_obs["rgb"])
    tex = u.model.tex("perturb_board").id
    first = u.model.tex_data[u.model.tex_adr[tex]:].copy()
    env.reset(seed=4)
    assert not np.array_equal(first, u.model.tex_data[u.model.tex_adr[tex]:])   # drawn anew
    env.reset(seed=3)
    adr, n = int(u.model.tex_adr[tex]), 3 * int(u.model.tex_width[tex] * u.model.tex_height[tex])
    u.model.tex_data[adr:adr + n] = 255
    for renderer in u._renderers.values():
        renderer.upload(textures=[tex])
    np.testing.assert_array_equal(u._observation()["rgb"], ref_obs["rgb"])


@pytest.mark.parametrize("task", ["lt-block8-b2b", "cliport-seen"])
def test_an_episode_renders_as_in_a_fresh_env_after_another_episode_changed_meshes_and_textures(
        task):
    levels = {"block_size": 3, "board_texture": 3, "distractors": 3}
    used = _env(task, levels)
    used.reset(seed=1)
    used.render()                      # the renderers hold the first episode's meshes
    obs, _ = used.reset(seed=2)
    fresh_obs, _ = _env(task, levels).reset(seed=2)
    np.testing.assert_array_equal(obs["rgb"], fresh_obs["rgb"])
    np.testing.assert_array_equal(used.render(), _fresh_render(task, levels, 2))


def _fresh_render(task: str, levels: dict, seed: int) -> np.ndarray:
    env = _env(task, levels)
    env.reset(seed=seed)
    return env.render()
