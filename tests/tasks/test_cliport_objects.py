"""Block and bowl builders: names, sizes, masses, and real mj_step physics in the bowl."""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import pytest

from sandbox.scene import TabletopConfig, tabletop
from tasks.cliport import objects as obj
from tasks.cliport.episode import add_layout, sample_episode
from tasks.cliport.rewards import success

BOWL_XY = (0.5, 0.0)


def _scene(fixed: bool = True, block=None, bowl_z: float = 0.0):
    spec = tabletop(TabletopConfig(timestep_s=0.002))  # plane floor at z = 0
    obj.add_bowl(spec, "bowl", (0.3, 0.5, 0.8, 1.0), fixed=fixed, pos=(*BOWL_XY, bowl_z),
                 yaw=0.2)
    if block is not None:
        pos, yaw = block
        obj.add_block(spec, "block", (1.0, 0.3, 0.3, 1.0), pos=pos, yaw=yaw)
    model = spec.compile()
    return model, mujoco.MjData(model)


def _box_vertices(model, data, geom_ids):
    out = []
    for g in geom_ids:
        rot = data.geom_xmat[g].reshape(3, 3)
        for signs in itertools.product((-1, 1), repeat=3):
            out.append(data.geom_xpos[g] + rot @ (np.array(signs) * model.geom_size[g]))
    return np.array(out)


def _radial(data, body) -> float:
    return math.dist(data.xpos[body, :2], BOWL_XY)


def test_block_names_and_properties():
    spec = mujoco.MjSpec()
    obj.add_block(spec, "block_target_0", (1, 0, 0), pos=(0.4, 0.1, 0.02), yaw=0.5)
    model = spec.compile()
    body = model.body("block_target_0")
    geom = model.geom("block_target_0")
    joint = model.joint("block_target_0")
    assert joint.type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert body.mass[0] == pytest.approx(obj.BLOCK_MASS_KG)
    assert np.allclose(geom.size, [0.02] * 3) and obj.BLOCK_SIZE_M == 0.04
    assert geom.friction[0] == 1.0 and geom.condim[0] == 3
    # Inertia of a solid 4 cm cube at 0.01 kg (not the URDF's diag(1)).
    assert np.allclose(body.inertia, 0.01 * (0.04**2 + 0.04**2) / 12)
    with pytest.raises(ValueError, match="already"):
        obj.add_block(spec, "block_target_0", (1, 0, 0))


def test_bowl_names_size_and_mass():
    for fixed in (True, False):
        spec = mujoco.MjSpec()
        obj.add_bowl(spec, "bowl_target_0", (0, 0, 1), fixed=fixed)
        model = spec.compile()
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        body = model.body("bowl_target_0").id
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body]
        assert len(geoms) >= 13
        assert all(model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX for g in geoms)
        assert all(model.geom(g).name.startswith("bowl_target_0/") for g in geoms)
        assert all(model.geom_friction[g][0] == 1.0 and model.geom_condim[g] == 3
                   for g in geoms)
        assert model.body_subtreemass[body] == pytest.approx(obj.BOWL_MASS_KG)
        if fixed:
            assert model.njnt == 0
        else:
            assert model.joint("bowl_target_0").type[0] == mujoco.mjtJoint.mjJNT_FREE
        walls = [g for g in geoms if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
        v = _box_vertices(model, data, walls)
        across = v[:, :2].max(axis=0) - v[:, :2].min(axis=0)
        assert np.all((across > 0.1149) & (across < 0.1181))
        assert np.hypot(v[:, 0], v[:, 1]).max() == pytest.approx(obj.BOWL_RADIUS_M)
        assert v[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        assert v[:, 2].max() == pytest.approx(obj.BOWL_HEIGHT_M) and obj.BOWL_HEIGHT_M == 0.036
    assert obj.BOWL_FLOOR_TOP_M == pytest.approx(0.01)
    assert obj.BOWL_INNER_FLOOR_RADIUS_M > obj.BLOCK_SIZE_M / math.sqrt(2)


def _at_rest(data) -> bool:
    # The original's settle test is linear speed < 5e-3 m/s; we ask for much less.
    return np.linalg.norm(data.qvel[:3]) < 1e-3 and np.abs(data.qvel[3:6]).max() < 0.05


@pytest.mark.parametrize("offset, yaw", [((0.0, 0.0), 0.0), ((0.012, -0.008), 0.7),
                                         ((-0.015, 0.01), 2.0)])
def test_dropped_block_comes_to_rest_inside_the_bowl(offset, yaw):
    start = (BOWL_XY[0] + offset[0], BOWL_XY[1] + offset[1], 0.10)
    model, data = _scene(block=(start, yaw))
    block = model.body("block").id
    for _ in range(1000):  # 2 s
        mujoco.mj_step(model, data)
    assert _at_rest(data)
    assert _radial(data, block) < obj.BOWL_INNER_FLOOR_RADIUS_M
    z = data.xpos[block, 2]
    assert z > obj.BOWL_FLOOR_TOP_M + obj.BLOCK_SIZE_M / 2 - 0.002  # on the floor plate
    assert success({"block": data.xpos[block]}, {"bowl": data.xpos[model.body("bowl").id]})


@pytest.mark.parametrize("seed", range(6))
def test_block_dropped_off_centre_rests_on_the_wall_inside(seed):
    rng = np.random.default_rng(seed)
    r, a = rng.uniform(0.02, 0.035), rng.uniform(0, 2 * math.pi)
    start = (BOWL_XY[0] + r * math.cos(a), BOWL_XY[1] + r * math.sin(a), 0.08)
    model, data = _scene(block=(start, rng.uniform(0, 2 * math.pi)))
    block = model.body("block").id
    for _ in range(1500):  # 3 s
        mujoco.mj_step(model, data)
    assert _at_rest(data)
    assert _radial(data, block) < obj.BOWL_INNER_RIM_RADIUS_M
    assert data.xpos[block, 2] > obj.BOWL_FLOOR_TOP_M + obj.BLOCK_SIZE_M / 2 - 0.002


@pytest.mark.parametrize("direction", [0.2, 0.2 + math.pi / obj.BOWL_N_WALLS, 2.5])
@pytest.mark.parametrize("yaw", [0.0, math.pi / 4])
def test_block_pushed_hard_against_the_wall_stays_inside(direction, yaw):
    # The bowl turned by 0.2: direction 0.2 hits a wall's middle, +pi/16 a joint between walls.
    model, data = _scene(block=((*BOWL_XY, 0.031), yaw))
    block = model.body("block").id
    for _ in range(100):
        mujoco.mj_step(model, data)
    for force in (2.0, 20.0):  # 20 N sideways on a 10 g block, pressed down so it cannot climb
        data.xfrc_applied[block, :3] = [force * math.cos(direction),
                                        force * math.sin(direction), -2 * force]
        for _ in range(500):
            mujoco.mj_step(model, data)
            assert _radial(data, block) < obj.BOWL_INNER_RIM_RADIUS_M
        assert data.xpos[block, 2] > obj.BOWL_FLOOR_TOP_M + obj.BLOCK_SIZE_M / 2 - 0.002
        assert min(data.contact.dist[:data.ncon]) > -0.002  # < 2 mm into a 10 mm wall
    data.xfrc_applied[:] = 0
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert _radial(data, block) < obj.BOWL_INNER_FLOOR_RADIUS_M


def test_fast_block_is_stopped_by_the_wall():
    model, data = _scene(block=((*BOWL_XY, 0.031), 0.3))
    block = model.body("block").id
    for _ in range(50):
        mujoco.mj_step(model, data)
    data.qvel[0] = 5.0  # 5 m/s at the wall, 1 cm per step; pressed down so it cannot hop out
    data.xfrc_applied[block, 2] = -2.0
    for _ in range(500):
        mujoco.mj_step(model, data)
        assert _radial(data, block) < obj.BOWL_INNER_RIM_RADIUS_M


def test_movable_bowl_settles_flat_and_holds_a_block():
    model, data = _scene(fixed=False, block=((*BOWL_XY, 0.08), 0.4), bowl_z=0.005)
    bowl, block = model.body("bowl").id, model.body("block").id
    for _ in range(1000):
        mujoco.mj_step(model, data)
    assert _at_rest(data) and np.abs(data.qvel).max() < 1e-3
    assert data.xpos[bowl, 2] == pytest.approx(0.0, abs=5e-4)
    assert abs(data.xmat[bowl, 8] - 1.0) < 1e-6  # upright
    assert math.dist(data.xpos[bowl, :2], BOWL_XY) < 1e-3
    assert _radial(data, block) < obj.BOWL_INNER_FLOOR_RADIUS_M


def test_sampled_layout_compiles_and_rests():
    layout = sample_episode(3, "seen", "train")
    spec = tabletop(TabletopConfig())
    add_layout(spec, layout)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    start = data.xpos.copy()
    for _ in range(250):
        mujoco.mj_step(model, data)
    assert np.abs(data.xpos - start).max() < 1e-3  # nothing overlaps at spawn, nothing moves
    n_joints = layout.n_blocks + len(layout.distractors)
    assert model.njnt == n_joints  # target bowls have no joint
