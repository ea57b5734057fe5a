"""The LanguageTable block catalogue, its generated meshes and blocks.xml."""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import pytest

from sandbox.assets import asset_path
from tasks.language_table import block_meshes
from tasks.language_table import blocks as B

FOOTPRINT_TOL_M = 0.0005


def _compile(names) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    B.add_blocks(spec, names)
    return spec.compile()


def _scene_with_floor(names) -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = mujoco.MjSpec()
    floor = spec.worldbody.add_geom()
    floor.name = "floor"
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [1.0, 1.0, 0.1]
    floor.friction = [0.5, 0.005, 0.0001]
    B.add_blocks(spec, names)
    model = spec.compile()
    return model, mujoco.MjData(model)


def _mesh_vertices_in_body(model: mujoco.MjModel, geom: str) -> np.ndarray:
    """Compiled mesh vertices in the body frame (MuJoCo re-centres meshes on their COM)."""
    g = model.geom(geom)
    mesh = int(model.geom_dataid[g.id])
    adr, num = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, g.quat)
    return model.mesh_vert[adr : adr + num] @ rot.reshape(3, 3).T + g.pos


def _set_free_pose(model, data, name, pos, yaw=0.0, tilt=0.0):
    adr = model.jnt_qposadr[model.joint(f"block_{name}").id]
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, [tilt, 0.5 * tilt, yaw], "xyz")
    data.qpos[adr : adr + 7] = [*pos, *quat]


# --- catalogue -----------------------------------------------------------------------------


def test_catalogue_order_and_sets():
    assert B.ALL_BLOCKS[:5] == ("red_moon", "red_cube", "red_star", "red_pentagon", "blue_moon")
    assert B.ALL_BLOCKS == tuple(f"{c}_{s}" for c in B.COLORS for s in B.SHAPES)
    assert list(B.COLORS) == ["red", "blue", "green", "yellow"]
    assert B.SHAPES == ("moon", "cube", "star", "pentagon")
    assert B.BLOCK_SETS["block4"] == ("red_moon", "blue_cube", "green_star", "yellow_pentagon")
    assert B.BLOCK_SETS["block8"] == (
        "red_moon", "red_pentagon", "blue_moon", "blue_cube",
        "green_cube", "green_star", "yellow_star", "yellow_pentagon",
    )  # fmt: skip
    assert B.BLOCK_SETS["nchoosek"] == B.ALL_BLOCKS
    assert B.block_color("yellow_pentagon") == "yellow"
    assert B.block_shape("yellow_pentagon") == "pentagon"


@pytest.mark.parametrize(
    "call",
    [
        lambda: B.block_color("purple_pole"),
        lambda: B.block_shape("red_triangle"),
        lambda: B.footprint_polygon("triangle"),
        lambda: B.add_blocks(mujoco.MjSpec(), ["red_moon", "purple_pole"]),
        lambda: B.add_blocks(mujoco.MjSpec(), ["red_moon", "red_moon"]),
        lambda: block_meshes.profile("triangle"),
    ],
)
def test_unknown_names_raise(call):
    with pytest.raises(ValueError, match="valid|repeated"):
        call()


def test_unknown_block_lists_valid_names():
    with pytest.raises(ValueError, match="red_moon, red_cube"):
        B.block_color("purple_pole")


def test_add_blocks_twice_raises():
    spec = mujoco.MjSpec()
    B.add_blocks(spec, ["red_moon"])
    with pytest.raises(ValueError, match="once"):
        B.add_blocks(spec, ["blue_cube"])


# --- compiled model ------------------------------------------------------------------------


@pytest.mark.parametrize("block_set", list(B.BLOCK_SETS))
def test_block_sets_compile_with_prefixed_names(block_set):
    names = B.BLOCK_SETS[block_set]
    model = _compile(names)
    assert model.nbody == 1 + len(names)
    assert model.nmesh == 4 and model.nmat == 4
    for name in names:
        body = model.body(f"block_{name}")
        joint = model.joint(f"block_{name}")
        geom = model.geom(f"block_{name}")
        assert model.jnt_type[joint.id] == mujoco.mjtJoint.mjJNT_FREE
        assert model.jnt_bodyid[joint.id] == body.id
        assert model.geom_bodyid[geom.id] == body.id
        assert model.body_geomnum[body.id] == 1  # one geom: render + collision
        assert model.mesh(int(model.geom_dataid[geom.id])).name == f"block_{B.block_shape(name)}"


def test_physical_properties_and_colours():
    model = _compile(B.ALL_BLOCKS)
    for name in B.ALL_BLOCKS:
        body, geom = model.body(f"block_{name}"), model.geom(f"block_{name}")
        assert body.mass[0] == pytest.approx(B.BLOCK_MASS_KG)
        assert geom.type[0] == mujoco.mjtGeom.mjGEOM_MESH
        assert geom.condim[0] == 3
        assert geom.friction[0] == pytest.approx(0.25)
        assert np.all(body.inertia > 0)
        rgba = model.mat_rgba[int(geom.matid[0])]
        np.testing.assert_allclose(rgba, B.COLORS[B.block_color(name)], atol=1e-6)
        assert model.material(int(geom.matid[0])).name == f"block_{B.block_color(name)}"


@pytest.mark.parametrize("shape", B.SHAPES)
def test_compiled_footprint_and_height(shape):
    model = _compile([f"red_{shape}"])
    verts = _mesh_vertices_in_body(model, f"block_red_{shape}")
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    fx, fy = B.FOOTPRINT_M[shape]
    assert hi[0] - lo[0] == pytest.approx(fx, abs=FOOTPRINT_TOL_M)
    assert hi[1] - lo[1] == pytest.approx(fy, abs=FOOTPRINT_TOL_M)
    # Origin at the footprint bounding-box centre, bottom face at z = 0.
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-6)
    assert lo[2] == pytest.approx(0.0, abs=1e-6)
    assert hi[2] == pytest.approx(B.BLOCK_HEIGHT_M, abs=1e-6)
    assert 8 <= len(verts) <= 400


def test_table_footprints():
    assert B.FOOTPRINT_M == {
        "cube": (0.0397, 0.0397),
        "moon": (0.0525, 0.0257),
        "pentagon": (0.0444, 0.0413),
        "star": (0.0444, 0.0408),
    }
    assert B.BLOCK_HEIGHT_M == 0.0381


def test_friction_combines_like_bullet():
    """MuJoCo's max rule with block 0.25 / floor 0.5 gives block-floor 0.5, block-block 0.25."""
    model, data = _scene_with_floor(["red_cube", "blue_cube"])
    # Sunk 0.5 mm into the floor and overlapping each other by 1 mm, so all contacts exist.
    _set_free_pose(model, data, "red_cube", (0.0, 0.0, -0.0005))
    _set_free_pose(model, data, "blue_cube", (B.FOOTPRINT_M["cube"][0] - 0.001, 0.0, -0.0005))
    mujoco.mj_forward(model, data)
    floor = model.geom("floor").id
    seen = {}
    for con in data.contact[: data.ncon]:
        kind = "floor" if floor in (con.geom1, con.geom2) else "block"
        seen[kind] = con.friction[0]
    assert seen == {"floor": pytest.approx(0.5), "block": pytest.approx(0.25)}


@pytest.mark.parametrize("shape", B.SHAPES)
def test_dropped_block_rests_flat(shape):
    """Dropped tilted from 3 cm, each block settles on its bottom face at z ~ 0 and stays put.

    The star and pentagon (whose hulls have 5 bottom corners) keep a tiny rocking of about
    0.015 rad/s and < 0.02 deg: the plane-mesh collider keeps 4 contact points, and which 4
    changes from step to step. Their position does not drift.
    """
    name = f"green_{shape}"
    model, data = _scene_with_floor([name])
    _set_free_pose(model, data, name, (0.1, -0.05, 0.03), yaw=0.7, tilt=0.15)
    for _ in range(1500):  # 3 s at the default 2 ms step
        mujoco.mj_step(model, data)
    body = data.body(f"block_{name}")
    start = body.xpos.copy()
    adr = model.jnt_dofadr[model.joint(f"block_{name}").id]
    for _ in range(500):
        mujoco.mj_step(model, data)
        assert body.xmat.reshape(3, 3)[2, 2] > math.cos(math.radians(0.1))  # flat
        assert np.linalg.norm(data.qvel[adr : adr + 3]) < 1e-3  # m/s
        assert np.linalg.norm(data.qvel[adr + 3 : adr + 6]) < 0.05  # rad/s
    assert body.xpos[2] == pytest.approx(0.0, abs=1e-4)
    assert np.linalg.norm(body.xpos - start) < 1e-5


# --- footprint polygons --------------------------------------------------------------------


@pytest.mark.parametrize("shape", B.SHAPES)
def test_footprint_polygon_is_ccw_convex_hull(shape):
    hull = B.footprint_polygon(shape)
    assert hull.ndim == 2 and hull.shape[1] == 2 and len(hull) >= 4
    np.testing.assert_allclose(hull.max(0) - hull.min(0), B.FOOTPRINT_M[shape], atol=1e-9)
    edges = np.roll(hull, -1, axis=0) - hull
    assert np.all(edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1]
                  - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0] > 0)  # fmt: skip
    outline = block_meshes.profile(shape).outline
    for a, e in zip(hull, edges):  # every outline point on the inner side of every edge
        rel = outline - a
        assert np.all(e[0] * rel[:, 1] - e[1] * rel[:, 0] >= -1e-12)
    np.testing.assert_array_equal(B.footprint_polygon(f"blue_{shape}"), hull)


def test_moon_notch_faces_plus_y():
    """At x = 0 the moon is solid from the bottom up to y = +0.006, then empty (the notch)."""
    outline = block_meshes.profile("moon").outline
    x, y = outline[:, 0], outline[:, 1]
    near = np.abs(x) < 0.002
    assert y[near].min() == pytest.approx(-0.01285, abs=2e-4)
    assert y[near & (y > 0)].max() == pytest.approx(0.006, abs=2e-4)
    assert block_meshes.MOON_AREA_CENTROID_Y < 0


# --- meshes --------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", B.SHAPES)
def test_mesh_is_closed_and_outward(shape):
    mesh = block_meshes.block_mesh(shape)
    edges = {(int(f[i]), int(f[(i + 1) % 3])) for f in mesh.faces for i in range(3)}
    assert len(edges) == 3 * len(mesh.faces)  # no directed edge used twice
    assert all((b, a) in edges for a, b in edges)  # each edge shared by two opposite faces
    tri = mesh.vertices[mesh.faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.all(np.linalg.norm(normals, axis=1) > 1e-12)  # no degenerate faces
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    area, _ = block_meshes.polygon_area_centroid(block_meshes.profile(shape).outline)
    if shape == "cube":  # the top chamfer removes 4 prisms of cross-section bevel^2 / 2
        bevel = block_meshes.CUBE_BEVEL_M
        prisms = 4 * (bevel**2 / 2) * (B.FOOTPRINT_M["cube"][0] - bevel)
        assert volume == pytest.approx(area * B.BLOCK_HEIGHT_M - prisms, rel=1e-3)
    else:
        assert volume == pytest.approx(area * B.BLOCK_HEIGHT_M, rel=1e-9)


def test_cube_top_cap_area():
    top = block_meshes.cube_profile(inset=block_meshes.CUBE_BEVEL_M).outline
    area, _ = block_meshes.polygon_area_centroid(top)
    assert area * 1e4 == pytest.approx(12.9, abs=0.05)


def test_regenerated_meshes_match_committed(tmp_path):
    for path in block_meshes.write_meshes(tmp_path):
        committed = asset_path("language_table", "blocks", path.name)
        assert path.read_bytes() == committed.read_bytes(), f"{path.name} is stale; regenerate"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(f"{s}.obj" for s in B.SHAPES)


# --- N_CHOOSE_K split ----------------------------------------------------------------------


def test_nchoosek_split():
    train, test = B.nchoosek_combinations("train"), B.nchoosek_combinations("test")
    assert (len(train), len(test)) == (52_158, 5_796)
    assert set(train).isdisjoint(test)
    everything = {
        c for k in range(4, 11) for c in itertools.combinations(B.ALL_BLOCKS, k)
    }  # fmt: skip
    assert len(everything) == 57_954
    assert set(train) | set(test) == everything
    assert {len(c) for c in train} == set(range(4, 11))
    # Regression pins for the seeded shuffle (RandomState(0) over the itertools order).
    assert train[0] == (
        "red_pentagon", "blue_moon", "blue_star", "blue_pentagon",
        "green_star", "yellow_star", "yellow_pentagon",
    )  # fmt: skip
    assert test[0] == (
        "red_moon", "red_cube", "red_pentagon", "blue_cube", "blue_star",
        "green_star", "green_pentagon", "yellow_cube", "yellow_star", "yellow_pentagon",
    )  # fmt: skip


def test_nchoosek_split_is_deterministic_and_copied():
    before = B.nchoosek_combinations("test")
    B.nchoosek_combinations("test").clear()  # callers get a copy; the cache is untouched
    assert B.nchoosek_combinations("test") == before
    B._split_combinations.cache_clear()  # recompute from scratch
    assert B.nchoosek_combinations("test") == before


def test_nchoosek_bad_split():
    with pytest.raises(ValueError, match="train, test"):
        B.nchoosek_combinations("validation")
