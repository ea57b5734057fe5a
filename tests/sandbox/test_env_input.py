"""Bad image sizes and malformed actions are refused at the env boundary with a message naming
what is valid; valid ones behave exactly as before (real MuJoCo envs of both task families)."""

import numpy as np
import pytest

from sandbox.cli import main
from sandbox.env import MAX_IMAGE_SIDE
from tasks.cliport.env import make_env as make_cliport_env
from tasks.language_table.env import make_env


@pytest.fixture(scope="module")
def env():
    e = make_env("block4", "b2b", image_size=None)
    e.reset(seed=0)
    yield e
    e.close()


@pytest.fixture(scope="module")
def cliport_env():
    e = make_cliport_env("seen", "test", image_size=None)
    e.reset(seed=0)
    yield e
    e.close()


BAD_SIZES = [(0, 0), (-1, -1), (100000, 100000), (1.5, 2.7), (True, True), (64,), (64, 64, 3),
             ("64", "64"), 64, (float("nan"), 64), (MAX_IMAGE_SIDE + 1, 64)]


@pytest.mark.parametrize("size", BAD_SIZES, ids=repr)
@pytest.mark.parametrize("which", ["image_size", "render_size"])
def test_bad_image_size_is_refused_naming_the_range(size, which):
    with pytest.raises(ValueError) as err:
        make_env("block4", "b2b", **{which: size})
    message = str(err.value)
    assert which in message and f"1 to {MAX_IMAGE_SIDE}" in message and "whole" in message


@pytest.mark.parametrize("size", [(32, 48), [32, 48], (32.0, 48.0), np.array([32, 48])],
                         ids=repr)
def test_valid_image_sizes_still_work(size):
    e = make_env("block4", "b2b", image_size=size, render_mode="rgb_array")
    try:
        obs, _ = e.reset(seed=0)
        assert obs["rgb"].shape == (32, 48, 3)
        assert e.render().shape == (32, 48, 3)
        assert all(type(s) is int for s in e.image_size)
    finally:
        e.close()


BAD_ACTIONS = [np.zeros((1, 2)), np.zeros((2, 1)), np.zeros(2, dtype=bool), [True, False],
               np.zeros(2, dtype=complex), np.array(["0.01", "0.02"]), ["0.01", "0.02"],
               [0.01, None], [[0.01], 0.02], np.zeros(3), 0.01, "up"]


@pytest.mark.parametrize("action", BAD_ACTIONS, ids=repr)
def test_malformed_action_is_refused_naming_shape_and_dtype(env, action):
    before = env.elapsed_steps
    with pytest.raises(ValueError) as err:
        env.step(action)
    message = str(err.value)
    assert "shape (2,)" in message and "float32" in message and "got" in message
    assert env.elapsed_steps == before


def _effector_after(action):
    e = make_env("block4", "b2b", image_size=None)
    try:
        e.reset(seed=3)
        e.step(action)
        return e.controller.target_xy.copy()
    finally:
        e.close()


@pytest.mark.parametrize("action", [np.array([0.03, -0.02], dtype=np.float32),
                                    np.array([0.03, -0.02]), [0.03, -0.02], (0.03, -0.02),
                                    [np.float32(0.03), -0.02]], ids=repr)
def test_valid_actions_still_step(env, action):
    before = env.elapsed_steps
    env.step(action)
    assert env.elapsed_steps == before + 1


def test_valid_action_forms_move_the_robot_alike():
    reference = _effector_after(np.array([0.03, -0.02], dtype=np.float32))
    assert np.allclose(_effector_after((0.03, -0.02)), reference, atol=1e-6)
    assert np.allclose(_effector_after(np.array([0, 0])), _effector_after([0.0, 0.0]))
    # out of range is clipped by the controller, as before
    assert np.allclose(_effector_after([1.0, -1.0]), _effector_after([0.1, -0.1]))


@pytest.mark.parametrize("action", [np.zeros((1, 6)), np.zeros(6, dtype=bool),
                                    np.zeros(6, dtype=complex), ["0.5"] * 6], ids=repr)
def test_cliport_malformed_action_is_refused(cliport_env, action):
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        cliport_env.step(action)


def test_cliport_valid_action_still_steps(cliport_env):
    cliport_env.reset(seed=0)
    action = (cliport_env.action_space.low + cliport_env.action_space.high) / 2
    cliport_env.step(action.tolist())
    cliport_env.reset(seed=0)
    cliport_env.step(action.astype(np.float64))


@pytest.mark.parametrize("size", ["5000x5000", "64x4097"])
def test_eval_refuses_a_bad_image_size_before_any_episode(tmp_path, capsys, size):
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--task", "lt-block4-b2b", "--agent", "oracle", "--episodes", "1",
              "--max-steps", "1", "--no-video", "--no-progress", "--image-size", size,
              "--out", str(tmp_path / "eval")])
    assert exc.value.code == 2
    assert f"1 to {MAX_IMAGE_SIDE}" in capsys.readouterr().err
    assert not (tmp_path / "eval" / "results.json").exists()
