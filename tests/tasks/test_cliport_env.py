"""PutBlockInBowl on real physics: the pick-and-place primitive, suction, success, the oracle."""

import gymnasium as gym
import numpy as np
import pytest

import tasks  # noqa: F401  (registers the Gymnasium ids)
from tasks.cliport.env import make_env
from tasks.cliport.oracle import PutBlockInBowlOracle
from tasks.cliport.rewards import POS_EPS


@pytest.fixture(scope="module")
def env():
    e = make_env("seen", "test", render_mode="rgb_array", image_size=(96, 96))
    yield e
    e.close()


def _state_digest(obs):
    return {n: [round(float(v), 12) for v in s["position"]] + [s["color"]]
            for n, s in obs["state"].items()}


def test_reset_is_deterministic_and_observations_fit_the_space(env):
    a, info = env.reset(seed=10001)
    env.step(PutBlockInBowlOracle(env).act(a))
    b, _ = env.reset(seed=10001)
    assert _state_digest(a) == _state_digest(b) and a["instruction"] == b["instruction"]
    np.testing.assert_array_equal(a["rgb"], b["rgb"])
    assert env.observation_space.contains(a)
    assert a["instruction"].startswith("put the ") and a["instruction"].endswith(" bowl")
    assert 8 <= sum(s["on_table"] for s in a["state"].values()) <= 12
    c, _ = env.reset(seed=10003)
    assert _state_digest(c) != _state_digest(a)


def test_oracle_solves_episodes_and_says_done(env):
    oracle = PutBlockInBowlOracle(env)
    for seed in (10001, 10005, 10009):
        obs, info = env.reset(seed=seed)
        assert info["goal_distance"] >= POS_EPS           # no block starts in its bowl
        total, steps = 0.0, 0
        terminated = truncated = False
        while not (terminated or truncated):
            obs, reward, terminated, truncated, info = env.step(oracle.act(obs))
            total += reward
            steps += 1
        assert info["success"] and terminated and steps == info["n_blocks"]
        assert info["goal_distance"] < POS_EPS
        assert abs(total - 1.0) < 1e-9  # partial credit adds up to 1
        assert obs["instruction"] == "done placing blocks in bowls."
        assert not env.data.eq_active.any()  # nothing stays welded


def test_partial_credit_per_block(env):
    oracle = PutBlockInBowlOracle(env)
    for seed in range(10001, 10101, 2):
        obs, info = env.reset(seed=seed)
        if info["n_blocks"] == 2:
            break
    obs, reward, terminated, *_ = env.step(oracle.act(obs))
    assert reward == pytest.approx(0.5) and not terminated


def test_empty_pick_is_a_failed_grasp_and_the_step_limit_applies(env):
    obs, info = env.reset(seed=10001)
    before = _state_digest(obs)
    empty = np.array([0.30, 0.45, 0.04, 0.5, 0.0, 0.05])  # over bare table
    steps = 0
    terminated = truncated = False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(empty)
        steps += 1
        assert info["grasped"] is None and not info["placed"] and reward == 0.0
    assert truncated and steps == info["n_blocks"] + 1
    after = _state_digest(obs)
    for name, pos in before.items():  # nothing teleported
        assert np.linalg.norm(np.array(pos[:3]) - np.array(after[name][:3])) < 0.01, name


def test_bad_actions():
    e = make_env("seen", "test", image_size=None)
    e.reset(seed=10001)
    with pytest.raises(ValueError, match="finite"):
        e.step(np.array([np.nan, 0, 0, 0.5, 0, 0.05]))
    with pytest.raises(ValueError, match="shape"):
        e.step(np.zeros(3))
    with pytest.raises(ValueError, match="valid: seen, unseen, full"):
        make_env("rainbow", "test")
    with pytest.raises(ValueError, match="valid: train, val, test"):
        make_env("seen", "holdout")


def test_place_outside_the_workspace_is_clipped():
    e = make_env("seen", "test", image_size=None)
    obs, info = e.reset(seed=10001)
    pick = PutBlockInBowlOracle(e).act(obs)[:3]
    obs, *_ , info = e.step(np.concatenate([pick, [2.0, -3.0, 0.05]]))
    held = info["grasped"]
    assert held is not None and info["placed"]
    x, y = obs["state"][held]["position"][:2]
    assert 0.25 - 0.03 <= x <= 0.75 + 0.03 and -0.5 - 0.03 <= y <= 0.5 + 0.03
    assert not e.data.eq_active.any()


def test_success_rule_at_the_threshold(env):
    obs, info = env.reset(seed=10001)
    task = env.task
    bowl = task.layout.target_bowls[0].name
    centre = task.xy(env.data, bowl)
    blocks = [p.name for p in task.layout.target_blocks]
    for inside, offset in ((True, 0.0499), (False, 0.0501)):
        for k, b in enumerate(blocks):
            a = task._qadr[b]
            angle = 2 * np.pi * k / len(blocks)
            env.data.qpos[a:a + 2] = centre + offset * np.array([np.cos(angle), np.sin(angle)])
        import mujoco
        mujoco.mj_forward(env.model, env.data)
        assert task.success(env.model, env.data) is inside


def test_recorded_frames_during_pick_and_place_and_segmentation():
    e = make_env("unseen", "test", render_mode="rgb_array", image_size=(64, 64))
    e.record_frames = True
    obs, info = e.reset(seed=10001)
    assert len(e.take_frames()) == 1
    e.step(PutBlockInBowlOracle(e).act(obs))
    frames = e.take_frames()
    assert len(frames) > 15 and frames[0].shape == (64, 64, 3)
    assert not np.array_equal(frames[0], frames[-1])  # the arm moved
    labels, names = e.segmentation(size=(96, 96), camera="top")
    seen = set(np.unique(labels)) - {0, 255}         # 255: the robot (arm and suction cup)
    assert len(seen) >= len(names) - 1 and all(1 <= i <= len(names) for i in seen)


def test_gym_make_and_colour_split():
    e = gym.make("PutBlockInBowl-v0", variant="unseen", split="test", image_size=None)
    from tasks.cliport.colors import EVAL_COLORS

    for seed in range(5):
        _, info = e.reset(seed=seed)
        assert info["block_color"] in EVAL_COLORS and info["bowl_color"] in EVAL_COLORS


def test_place_yaw_turns_the_block():
    e = make_env("seen", "test", image_size=None, place_yaw=True)
    assert e.action_space.shape == (7,)
    obs, info = e.reset(seed=10001)
    before = {n: float(s["yaw"]) for n, s in obs["state"].items()}
    action = PutBlockInBowlOracle(e).act(obs)
    obs, _, _, _, info = e.step(np.concatenate([action, [np.pi / 4]]))
    name = info["grasped"]
    assert name is not None and info["placed"]
    turned = float(obs["state"][name]["yaw"]) - before[name]
    # The tool turned by pi/4 while holding the cube (4-fold symmetric: compare modulo pi/2).
    error = (turned - np.pi / 4 + np.pi / 4) % (np.pi / 2) - np.pi / 4
    assert abs(error) < 0.15, turned


def test_cli_runs_cliport_episodes(tmp_path):
    import json
    import subprocess
    import sys

    import av

    out = subprocess.run([sys.executable, "-m", "sandbox", "eval", "--task", "cliport-unseen",
                    "--agent", "oracle", "--episodes", "2", "--seed", "0", "--out", "o",
                    "--no-progress"], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    results = json.loads((tmp_path / "o" / "results.json").read_text())
    episodes = results["per_episode"]
    assert [e["seed"] for e in episodes] == [10001, 10003]  # the original's test seeds
    assert all(e["success"] for e in episodes)
    for e in episodes:
        with av.open(str(tmp_path / "o" / e["video"])) as c:
            stream = c.streams.video[0]
            n = sum(1 for _ in c.decode(video=0))
            assert (stream.width, stream.height) == (336, 336) and int(stream.average_rate) == 20
        assert n > 20
    assert (tmp_path / "o" / "results.md").exists() and (tmp_path / "o" / "success.png").exists()
