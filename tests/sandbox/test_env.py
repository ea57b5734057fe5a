"""The Gymnasium environment on real MuJoCo physics and EGL rendering."""

import json
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import cv2
import pytest

import tasks  # noqa: F401  (registers LanguageTable-v0)
from sandbox.render import ROBOT_LABEL
from tasks.language_table import board
from tasks.language_table.env import make_env


@pytest.fixture(scope="module")
def env():
    e = make_env("block4", "b2b", render_mode="rgb_array")
    yield e
    e.close()


def _digest(obs):
    state = {b: [*map(float, v["position"]), float(v["yaw"])] for b, v in obs["state"].items()}
    return {
        "instruction": obs["instruction"],
        "effector": obs["effector_translation"].tolist(),
        "state": state,
        "rgb_sum": int(obs["rgb"].astype(np.int64).sum()),
    }


def test_observation_keys_and_spaces(env):
    obs, info = env.reset(seed=3)
    assert set(obs) == {"rgb", "effector_translation", "effector_target_translation",
                        "instruction", "state"}
    assert obs["rgb"].shape == (180, 320, 3) and obs["rgb"].dtype == np.uint8
    assert env.observation_space.contains(obs)
    assert info["success"] is False
    for name, block in obs["state"].items():
        assert block["color"] in name and block["shape"] in name
    assert env.action_space.shape == (2,)
    np.testing.assert_allclose(env.action_space.high, 0.1)


def test_same_seed_same_scene_whatever_came_before(env):
    first, _ = env.reset(seed=11)
    env.reset(seed=5)
    for _ in range(5):
        env.step(env.action_space.sample())
    again, _ = env.reset(seed=11)
    assert _digest(first) == _digest(again)
    np.testing.assert_array_equal(first["rgb"], again["rgb"])
    other, _ = env.reset(seed=12)
    assert _digest(other) != _digest(first)


_CHILD = """
import json, numpy as np
from tasks.language_table.env import make_env
env = make_env("block4", "b2b")
obs, _ = env.reset(seed=11)
state = {b: [*map(float, v["position"]), float(v["yaw"])] for b, v in obs["state"].items()}
print(json.dumps({"instruction": obs["instruction"], "effector": obs["effector_translation"].tolist(),
                  "state": state, "rgb_sum": int(obs["rgb"].astype(np.int64).sum())}))
"""


def test_same_seed_same_scene_across_processes(env):
    out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True,
                         check=True)
    child = json.loads(out.stdout.strip().splitlines()[-1])
    mine, _ = env.reset(seed=11)
    assert child == json.loads(json.dumps(_digest(mine)))


def test_reset_spawns_valid_unsolved_non_overlapping_layouts():
    from tasks.language_table.blocks import footprint_polygon
    from tasks.language_table.spawn import _rotate, polygons_overlap

    e = make_env("block8", "b2bR", image_size=None)
    for seed in range(15):
        obs, info = e.reset(seed=seed)
        assert not info["success"]
        st = e.task.board_state(e.data)
        names = st.blocks_on_table
        outlines = [_rotate(footprint_polygon(b), st.block_yaw[b]) + st.xy(b) for b in names]
        for i in range(len(names)):
            xy = st.xy(names[i])
            assert board.SPAWN_X[0] - 0.002 <= xy[0] <= board.SPAWN_X[1] + 0.002
            assert np.linalg.norm(xy - st.effector_target_xy) > 0.06 - 1e-3
            for j in range(i):
                assert not polygons_overlap(outlines[i], outlines[j]), (seed, names[i], names[j])


def test_nan_action_raises_and_large_action_is_clipped(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    before = env.controller.target_xy.copy()
    env.step(np.array([5.0, -5.0]))
    moved = env.controller.target_xy - before
    expected = board.clip_to_workspace(before + np.array([0.1, -0.1])) - before
    np.testing.assert_allclose(moved, expected, atol=1e-12)


def test_target_is_clipped_to_the_workspace(env):
    env.reset(seed=0)
    for _ in range(12):
        obs, *_ = env.step(np.array([0.1, 0.1]))
    np.testing.assert_allclose(obs["effector_target_translation"], [board.X_MAX, board.Y_MAX],
                               atol=1e-6)
    assert np.linalg.norm(obs["effector_translation"] - [board.X_MAX, board.Y_MAX]) < 0.02


def test_bad_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="block4, block8, nchoosek"):
        make_env("block5", "b2b")
    with pytest.raises(ValueError, match="valid: b2b"):
        make_env("block4", "push_everything")
    with pytest.raises(ValueError, match="render_mode"):
        make_env("block4", "b2b", render_mode="human")


def test_gym_make_and_truncation():
    e = gym.make("LanguageTable-v0", blocks="block8", task="b2R", image_size=(64, 96),
                 max_episode_steps=3)
    obs, _ = e.reset(seed=1)
    assert obs["rgb"].shape == (64, 96, 3)
    results = [e.step(np.zeros(2)) for _ in range(3)]
    assert [r[3] for r in results] == [False, False, True]
    assert results[-1][4]["steps"] == 3


def test_nchoosek_uses_the_split_combinations():
    from tasks.language_table.blocks import nchoosek_combinations

    train = set(nchoosek_combinations("train"))
    test = set(nchoosek_combinations("test"))
    e_train = make_env("nchoosek", "b2b", split="train", image_size=None)
    e_test = make_env("nchoosek", "b2b", split="test", image_size=None)
    for seed in range(4):
        e_train.reset(seed=seed)
        e_test.reset(seed=seed)
        assert tuple(e_train.task.on_table) in train
        assert tuple(e_test.task.on_table) in test
        parked = [b for b in e_test.task.scene_blocks if b not in e_test.task.on_table]
        for b in parked:  # parked blocks are off the board and do not collide
            pos, _ = e_test.task.block_pose(e_test.data, b)
            assert pos[0] > 4.0
            assert e_test.model.geom_contype[e_test.task._geom[b]] == 0


def test_random_actions_keep_blocks_physical():
    """1000 random steps: blocks stay on the floor, upright-ish, and never fly."""
    e = make_env("block8", "b2b", image_size=None)
    max_speed = 0.0
    for ep in range(5):
        e.reset(seed=100 + ep)
        rng = np.random.default_rng(ep)
        for _ in range(200):
            e.step(rng.uniform(-0.1, 0.1, 2))
            for b in e.task.on_table:
                a, v = e.task._qadr[b], e.task._vadr[b]
                pos = e.data.qpos[a:a + 3]
                max_speed = max(max_speed, float(np.linalg.norm(e.data.qvel[v:v + 3])))
                assert -0.005 < pos[2] < 0.05, (b, pos)
                assert abs(pos[0]) < 2.0 and abs(pos[1]) < 2.0, (b, pos)
    # The pusher peaks near 1.7 m/s on a full 0.1 m step; a light block it hits may at most
    # about double that speed (elastic limit).
    assert max_speed < 3.5, max_speed


def _project(model, data, cam, xyz, width, height):
    cam_id = model.camera(cam).id
    pos, rot = data.cam_xpos[cam_id], data.cam_xmat[cam_id].reshape(3, 3)
    local = rot.T @ (np.asarray(xyz) - pos)
    f = 0.5 * height / np.tan(np.radians(model.cam_fovy[cam_id]) / 2)
    return width / 2 + f * local[0] / -local[2], height / 2 - f * local[1] / -local[2]


@pytest.mark.parametrize("xy,pixel", [((0.15, 0.0), (160, 25)), ((0.6, 0.0), (160, 180)),
                                      ((0.375, -0.3048), (34.7, 86)),
                                      ((0.375, 0.3048), (285, 86))])
def test_camera_matches_the_original_projection(env, xy, pixel):
    u, v = _project(env.model, env.data, "language_table", (*xy, 0.0), 320, 180)
    assert abs(u - pixel[0]) < 1.5 and abs(v - pixel[1]) < 1.5


def test_segmentation_masks_name_the_right_blocks(env):
    env.reset(seed=2)
    labels, names = env.segmentation()
    assert labels.shape == (180, 320)
    st = env.task.board_state(env.data)
    for i, name in enumerate(names, start=1):
        ys, xs = np.nonzero(labels == i)
        if len(xs) == 0:  # hidden behind the arm
            continue
        u, v = _project(env.model, env.data, "language_table", (*st.xy(name), 0.02), 320, 180)
        assert abs(xs.mean() - u) < 12 and abs(ys.mean() - v) < 12, name
        colour = env.render()[ys, xs].mean(axis=0)
        rgba = np.array(env.model.mat_rgba[env.model.geom_matid[env.task._geom[name]]][:3])
        assert np.argmax(colour) == np.argmax(rgba) or rgba.max() - rgba.min() < 0.7
    assert set(np.unique(labels)) <= set(range(len(names) + 1)) | {ROBOT_LABEL}
    # the robot (arm and pusher) is labelled too, where the camera sees it
    robot = labels == ROBOT_LABEL
    assert robot.any()
    ids = env.renderer(env.render_size).geom_ids(env.data, env.camera)
    assert set(np.unique(ids[robot])) <= set(env.task.robot_geoms(env.model).tolist())


def test_image_is_upright(env):
    """Blocks nearer the robot (smaller x) are higher in the image; +y is the image right."""
    checked = 0
    for seed in range(3):
        env.reset(seed=seed)
        labels, names = env.segmentation()
        st = env.task.board_state(env.data)
        seen = []
        for i, name in enumerate(names, start=1):
            ys, xs = np.nonzero(labels == i)
            if len(xs) > 20:
                seen.append((st.xy(name), xs.mean(), ys.mean()))
        for a in seen:
            for b in seen:
                if a[0][0] + 0.05 < b[0][0]:
                    assert a[2] < b[2]
                    checked += 1
                if a[0][1] + 0.05 < b[0][1]:
                    assert a[1] < b[1]
                    checked += 1
    assert checked > 3


def test_gymnasium_env_checker_passes():
    """Gymnasium's own checker: spaces, seeding determinism, render, step API."""
    import warnings

    from gymnasium.utils.env_checker import check_env

    e = gym.make("LanguageTable-v0", blocks="block4", task="b2b", render_mode="rgb_array",
                 image_size=(64, 96))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(e.unwrapped, skip_render_check=False)
    assert not [w for w in caught if "infinity" in str(w.message)]


def test_squash_framing_shows_the_whole_board_and_crop_cuts_its_sides():
    """224x224 frames: ``squash`` is the camera's full 320x180 view resized (a block at the
    board's side is seen where the original sees it), ``crop`` keeps the vertical FOV and
    loses the sides; the camera's own size is the same either way."""
    native = make_env(image_size=(180, 320))
    frames = {f: make_env(image_size=(224, 224), render_size=(224, 224), framing=f)
              for f in ("squash", "crop")}
    try:
        for env in (native, *frames.values()):
            env.reset(seed=5)
            block = env.task.scene_blocks[0]
            qadr = env.model.joint(f"block_{block}").qposadr[0]
            env.data.qpos[qadr:qadr + 2] = (0.375, 0.27)   # near the board's right edge
            mujoco.mj_forward(env.model, env.data)
        full, names = native.segmentation()
        label = names.index(block) + 1
        u, v = _project(native.model, native.data, "language_table", (0.375, 0.27, 0.02), 320, 180)
        ys, xs = np.nonzero(full == label)
        assert abs(xs.mean() - u) < 6 and abs(ys.mean() - v) < 6
        squash, _ = frames["squash"].segmentation()
        ys2, xs2 = np.nonzero(squash == label)
        assert abs(xs2.mean() - u * 224 / 320) < 4 and abs(ys2.mean() - v * 224 / 180) < 4
        crop, _ = frames["crop"].segmentation()
        assert not (crop == label).any()     # off the square frame's right side
        # the colour frame is the native view resized: same picture, same place
        rgb = frames["squash"].renderer((224, 224)).rgb(frames["squash"].data, "language_table")
        ref = cv2.resize(native.renderer((224, 398)).rgb(native.data, native.camera),
                         (224, 224), interpolation=cv2.INTER_AREA)
        assert np.abs(rgb.astype(int) - ref).mean() < 1.0
        assert native.renderer((180, 320)).source is None   # the camera's own size: no resize
    finally:
        for env in (native, *frames.values()):
            env.close()


def test_unknown_framing_names_the_valid_ones():
    with pytest.raises(ValueError, match="valid: squash, crop"):
        make_env(framing="stretch")
