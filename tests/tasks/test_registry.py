"""Every registered task builds, resets, steps, and has an oracle (like dm_control's suite test)."""

import numpy as np
import pytest

from sandbox import registry
from tasks.language_table import BLOCK_SET_NAMES, FAMILIES

NAMES = sorted(registry.tasks())


def test_names_cover_every_family_and_block_set():
    for blocks in BLOCK_SET_NAMES:
        for family in FAMILIES:
            assert f"lt-{blocks}-{family}" in NAMES
            if blocks == "nchoosek":
                assert f"lt-nchoosek-test-{family}" in NAMES


def test_distribution_tags():
    tags = {n: registry.get_task(n).tags for n in NAMES}
    assert "train" in tags["lt-block4-b2b"]
    assert "unseen-template" in tags["lt-block4-b2bR"] and "train" not in tags["lt-block4-b2bR"]
    assert "unseen-scene" in tags["lt-block8-b2b"]
    assert "unseen-scene" in tags["lt-nchoosek-test-b2b"]
    assert "unseen-scene" not in tags["lt-nchoosek-b2b"]


@pytest.mark.parametrize("name", NAMES)
def test_every_task_runs(name):
    spec = registry.get_task(name)
    env = spec.make_env(image_size=None, max_episode_steps=3)
    obs, info = env.reset(seed=0)
    assert obs["instruction"] and not info["success"]
    agent = registry.make_agent("oracle", spec, env, seed=0)
    agent.reset(obs, info)
    for _ in range(3):
        action = agent.act(obs)
        assert env.action_space.contains(np.asarray(action, dtype=np.float32))
        obs, reward, terminated, truncated, info = env.step(action)
        assert np.all(np.isfinite(obs["effector_translation"]))
    assert terminated or truncated


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(KeyError, match="valid tasks: cliport-full, .*lt-block4-b2R"):
        registry.get_task("lt-block4-push")
    spec = registry.get_task("lt-block4-b2b")
    with pytest.raises(KeyError, match="valid agents: gt-slots, gt-slots-readout, gt-slots-state, "
                                      "oracle, random, slotdit, slotdit-readout, slotdit-state"):
        registry.make_agent("slotdit-xl", spec, None, 0)


def test_snapshot_restores_an_episode_into_a_replica_env():
    """A shadow env (the task's replica, reset with the same seed, then restored) continues the
    real episode exactly: what the GT-slots agent relies on to look ahead."""
    from sandbox.env import TabletopEnv

    spec = registry.get_task("lt-block4-b2b")
    env = spec.make_env(image_size=None)
    shadow = TabletopEnv(env.unwrapped.task.replica(), image_size=None)
    oracle = registry.make_agent("oracle", spec, env, 0)
    obs, info = env.reset(seed=11)
    oracle.reset(obs, info)
    for _ in range(3):
        obs, *_ = env.step(oracle.act(obs))
    shadow.reset(seed=11)
    shadow.restore(env.snapshot())
    action = np.array([0.02, -0.01])
    a, *_ = env.step(action)
    b, *_ = shadow.step(action)
    assert np.array_equal(a["effector_translation"], b["effector_translation"])
    assert all(np.array_equal(a["state"][k]["position"], b["state"][k]["position"])
               for k in a["state"])
    shadow.reset(seed=12)
    with pytest.raises(ValueError, match="seed 11 cannot be restored into .* seed 12"):
        shadow.restore(env.snapshot())


def test_a_cliport_replica_reset_with_the_seed_reproduces_the_episode():
    """CLIPort's replica (the GT-slots agents' look-ahead env) samples the same episode from the
    same seed, and restored to the real env's state after a pick-and-place, the next
    pick-and-place gives exactly the same scene in both."""
    from sandbox.env import TabletopEnv

    spec = registry.get_task("cliport-unseen")
    env = spec.make_env(image_size=None)
    shadow = TabletopEnv(env.unwrapped.task.replica(), image_size=None)
    assert shadow.task.name == env.unwrapped.task.name == "cliport-unseen-test"
    a, _ = env.reset(seed=5)
    b, _ = shadow.reset(seed=5)
    assert a["instruction"] == b["instruction"]
    assert all(np.array_equal(a["state"][k]["position"], b["state"][k]["position"])
               for k in a["state"])
    oracle = registry.make_agent("oracle", spec, env, 0)
    oracle.reset(a, {})
    obs, *_ = env.step(oracle.act(a))
    shadow.restore(env.snapshot())
    action = oracle.act(obs)
    a, *_ = env.step(action)
    b, *_ = shadow.step(action)
    assert all(np.array_equal(a["state"][k]["position"], b["state"][k]["position"])
               for k in a["state"])


def test_oracle_options_are_checked_against_the_task():
    lt = registry.get_task("lt-block4-b2b")
    env = lt.make_env(image_size=None)
    assert registry.make_agent("oracle", lt, env, 0, {"speed": "original"}).speed.free == 0.03
    with pytest.raises(ValueError, match="does not take \\['pace'\\]; its options: speed"):
        registry.make_agent("oracle", lt, env, 0, {"pace": "slow"})
    cp = registry.get_task("cliport-seen-train")
    with pytest.raises(ValueError, match="its options: none"):
        registry.make_agent("oracle", cp, cp.make_env(image_size=None), 0, {"speed": "original"})


def test_every_task_says_its_family_and_defaults():
    import dataclasses

    for name in NAMES:
        spec = registry.get_task(name)
        assert spec.family in ("language_table", "cliport") and spec.family in spec.tags, name
        assert spec.image_size is not None and spec.default_config()["mode"] in ("closed", "open")
    lt, cp = registry.get_task("lt-block8-b2R"), registry.get_task("cliport-seen-val")
    assert lt.default_config() == {"mode": "closed", "horizon": 9, "execute": 9}
    assert cp.default_config() == {"mode": "open", "horizon": 50, "execute": 1}
    assert (lt.image_size, lt.framing, cp.image_size) == ((180, 320), "squash", (336, 336))
    mine = lt.default_config()
    mine["horizon"] = 1                                  # a fresh copy each call
    assert lt.default_config()["horizon"] == 9
    assert len({lt, cp, registry.get_task("lt-block8-b2R")}) == 2     # hashable, frozen
    with pytest.raises(TypeError):
        lt.agent_defaults["horizon"] = 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        lt.family = "cliport"


@pytest.mark.parametrize("name", ["lt-block4-b2b", "cliport-seen"])
def test_a_task_builds_its_default_image_size(name):
    spec = registry.get_task(name)
    env = spec.make_env()
    try:
        assert env.observation_space["rgb"].shape == (*spec.image_size, 3)
    finally:
        env.close()
