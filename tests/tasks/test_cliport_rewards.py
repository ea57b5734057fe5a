"""Put-block-in-bowl success: xy distance < 0.05 to any target bowl's target point."""

from __future__ import annotations

import pytest

import numpy as np

from tasks.cliport.rewards import POS_EPS, blocks_in_bowls, goal_distance, progress, success

BOWL = (0.5, 0.0)


def test_threshold_is_strict_and_xy_only():
    assert POS_EPS == 0.05
    assert blocks_in_bowls({"b": (0.5 + 0.0499, 0.0)}, {"t": BOWL}) == {"b": True}
    assert blocks_in_bowls({"b": (0.5 + 0.0501, 0.0)}, {"t": BOWL}) == {"b": False}
    assert blocks_in_bowls({"b": (0.5, 0.0499)}, {"t": BOWL}) == {"b": True}
    assert blocks_in_bowls({"b": (0.5, -0.0501)}, {"t": BOWL}) == {"b": False}
    # Diagonal: Euclidean, not per-axis.
    assert blocks_in_bowls({"b": (0.5 + 0.036, 0.036)}, {"t": BOWL}) == {"b": False}
    assert blocks_in_bowls({"b": (0.5 + 0.035, 0.035)}, {"t": BOWL}) == {"b": True}
    # z is ignored (block centre at 3 cm in the bowl, or lifted high above it).
    assert blocks_in_bowls({"b": (0.5, 0.0, 0.03)}, {"t": (0.5, 0.0, 0.0)}) == {"b": True}
    assert blocks_in_bowls({"b": (0.5, 0.0, 0.25)}, {"t": BOWL}) == {"b": True}


def test_any_target_bowl_counts_and_blocks_may_share_one():
    bowls = {"bowl_target_0": (0.4, -0.2), "bowl_target_1": (0.6, 0.2)}
    blocks = {"block_target_0": (0.41, -0.2), "block_target_1": (0.6, 0.23)}
    assert blocks_in_bowls(blocks, bowls) == {"block_target_0": True, "block_target_1": True}
    shared = {"block_target_0": (0.41, -0.2), "block_target_1": (0.39, -0.21)}
    assert success(shared, bowls)
    assert progress(shared, bowls) == 1.0


def test_distractor_bowls_never_count():
    # Only target bowls are passed; a block sitting right in a distractor bowl is out.
    target_bowls = {"bowl_target_0": (0.4, -0.2)}
    distractor_bowl_xy = (0.6, 0.2)
    blocks = {"block_target_0": distractor_bowl_xy}
    assert blocks_in_bowls(blocks, target_bowls) == {"block_target_0": False}
    assert not success(blocks, target_bowls)
    assert blocks_in_bowls(blocks, {}) == {"block_target_0": False}


def test_progress_and_success():
    bowls = {"t": BOWL}
    blocks = {"a": (0.5, 0.0), "b": (0.5, 0.2), "c": (0.52, 0.01)}
    assert progress(blocks, bowls) == pytest.approx(2 / 3)
    assert not success(blocks, bowls)
    blocks["b"] = (0.5, 0.04)
    assert progress(blocks, bowls) == 1.0
    assert success(blocks, bowls)
    assert success({"a": (0.5 + 0.0499, 0.0)}, bowls)
    assert not success({"a": (0.5 + 0.0501, 0.0)}, bowls)
    with pytest.raises(ValueError):
        progress({}, bowls)


def test_goal_distance_is_the_farthest_block_from_its_nearest_bowl():
    bowls = {"t0": (0.4, -0.2), "t1": (0.6, 0.2)}
    blocks = {"a": (0.41, -0.2), "b": (0.6, 0.23, 0.1)}          # z ignored
    assert goal_distance(blocks, bowls) == pytest.approx(0.03)
    rng = np.random.default_rng(0)
    outcomes = set()
    for _ in range(200):                       # success is exactly the distance under POS_EPS
        blocks = {f"b{i}": rng.uniform([0.35, -0.25], [0.65, 0.25]) for i in range(3)}
        bowls = {f"t{i}": blocks[f"b{i}"] + rng.normal(0, 0.025, 2) for i in range(3)}
        outcomes.add(success(blocks, bowls))
        assert success(blocks, bowls) is (goal_distance(blocks, bowls) < POS_EPS)
    assert outcomes == {True, False}
    with pytest.raises(ValueError, match="target bowl"):
        goal_distance(blocks, {})
