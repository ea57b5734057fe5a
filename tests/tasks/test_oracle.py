"""The scripted oracle on real physics: it must solve every family (the data generator)."""

import numpy as np
import pytest

from tasks.language_table.env import make_env
from tasks.language_table.oracle import PUSHER_RADIUS_M, PushOracle, bounding_radius
from tasks.language_table.path_planning import GridPlanner, next_waypoint, segment_distance


def _episode(env, oracle, seed, actions=None):
    """One oracle episode to termination; the final info (its actions appended to
    ``actions`` when given)."""
    obs, info = env.reset(seed=seed)
    oracle.reset(obs, info)
    for _ in range(200):
        action = oracle.act(obs)
        if actions is not None:
            actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return info


@pytest.mark.parametrize("blocks,family", [
    ("block4", "b2b"), ("block4", "b2bR"), ("block4", "b2R"), ("block4", "b2abs"),
    ("block4", "separate"), ("block4", "point"), ("block8", "b2b"), ("nchoosek", "b2bR"),
])
def test_oracle_solves_seeded_episodes(blocks, family):
    env = make_env(blocks, family, image_size=None)
    oracle = PushOracle(env)
    solved, steps = 0, []
    for seed in range(6):
        info = _episode(env, oracle, seed)
        solved += info["success"]
        steps.append(info["steps"])
    assert solved >= 5, (blocks, family, solved, steps)


def test_oracle_is_deterministic():
    runs = []
    for _ in range(2):
        env = make_env("block8", "b2bR", image_size=None)
        oracle = PushOracle(env)
        obs, info = env.reset(seed=7)
        oracle.reset(obs, info)
        actions = []
        for _ in range(20):
            a = oracle.act(obs)
            actions.append(a)
            obs, *_ = env.step(a)
        runs.append(np.array(actions))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_b2bR_oracle_rarely_drags_the_anchor_block():
    env = make_env("block4", "b2bR", image_size=None)
    oracle = PushOracle(env)
    dragged = 0
    for seed in range(8):
        _episode(env, oracle, seed)
        dragged += env.task.reward.dragged(env.task.board_state(env.data))
    assert dragged <= 1, dragged


def test_tangent_waypoint_goes_around_a_circle():
    a, b = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    obstacle = (np.array([0.5, 0.01]), 0.1)
    w = next_waypoint(a, b, [obstacle])
    assert segment_distance(a, w, obstacle[0])[0] >= 0.1 - 1e-9
    assert w[1] < 0  # the side away from the circle's offset centre
    assert np.array_equal(next_waypoint(a, b, []), b)


def test_grid_planner_finds_the_gap_in_a_wall():
    planner = GridPlanner((0.0, 0.5), (-0.3, 0.3))
    # A wall of circles across y at x = 0.25 with one gap at y = 0.2.
    wall = [(np.array([0.25, y]), 0.035) for y in np.arange(-0.3, 0.15, 0.05)]
    start, goal = np.array([0.05, 0.0]), np.array([0.45, 0.0])
    pos = start
    for _ in range(200):
        nxt = planner.next_point(pos, goal, wall)
        step = nxt - pos
        pos = pos + step * min(1.0, 0.02 / max(np.linalg.norm(step), 1e-9))
        assert all(np.linalg.norm(pos - c) >= r - 0.002 for c, r in wall), pos
        if np.linalg.norm(pos - goal) < 1e-6:
            break
    assert np.linalg.norm(pos - goal) < 1e-6


def test_original_speed_keeps_the_original_caps_and_still_solves():
    """``speed="original"``: no step beyond the original's 0.03 (free space) / 0.035 x its
    slowdown, where the default travels at up to 0.05; both solve the same seeds."""
    env = make_env("block4", "b2b", image_size=None)
    sizes = {}
    for speed in ("fast", "original"):
        actions = []
        solved = sum(_episode(env, PushOracle(env, speed=speed), seed, actions)["success"]
                     for seed in range(4))
        assert solved >= 3, (speed, solved)
        sizes[speed] = float(np.linalg.norm(actions, axis=1).max())
    assert sizes["original"] <= 0.03 + 1e-6 < sizes["fast"], sizes
    with pytest.raises(ValueError, match="one of fast, original, slow"):
        PushOracle(env, speed="turbo")


def test_slow_speed_stays_under_a_quarter_of_the_fast_caps_and_solves():
    """``speed="slow"``: steps no larger than 0.0125 (a quarter of fast's 0.05), episodes
    several times longer than fast's on the same seeds, and most of them solved."""
    env = make_env("block4", "b2b", image_size=None)
    actions = {}
    for speed in ("fast", "slow"):
        actions[speed] = []
        solved = sum(_episode(env, PushOracle(env, speed=speed), seed, actions[speed])["success"]
                     for seed in range(3))
        assert solved >= 2, (speed, solved)
    assert float(np.linalg.norm(actions["slow"], axis=1).max()) <= 0.0125 + 1e-6
    steps = {k: len(v) for k, v in actions.items()}
    assert steps["slow"] > 2.5 * steps["fast"], steps


def test_original_slowdown_table():
    from tasks.language_table.oracle import SPEEDS, push_speed

    original = SPEEDS["original"]
    assert push_speed(original, 0.5) == pytest.approx(0.035 * 0.4)   # a subgoal 0.05 ahead
    assert push_speed(original, 0.03) == pytest.approx(0.035 * 0.3)
    assert push_speed(original, 0.01) == pytest.approx(0.035 * 0.2)
    assert push_speed(SPEEDS["fast"], 0.5) == pytest.approx(0.03)


def _first_approach_gap(env, oracle, seed):
    """The closest the pusher's edge comes to a block's bounding circle on its way to the first
    push (from step 2, past where it starts); None when it starts on a push line."""
    travelling = []
    move_to = oracle._move_to
    oracle._move_to = lambda *a, **k: travelling.append(True) or move_to(*a, **k)
    obs, info = env.reset(seed=seed)
    oracle.reset(obs, info)
    gaps = []
    for step in range(200):
        state = oracle._state()
        before = len(travelling)
        action = oracle.act(obs)
        if len(travelling) == before:   # the push branch: the approach is over
            break
        if step >= 2:
            gaps.append(min(np.linalg.norm(state.effector_xy - state.xy(b)) - bounding_radius(b)
                            - PUSHER_RADIUS_M for b in state.blocks_on_table))
        obs, *_ = env.step(action)
    return min(gaps) if gaps else None


def test_wider_clearance_keeps_the_approach_farther_from_blocks_and_still_solves():
    """``clearance=0.025``: on its way to the first push the pusher keeps about 0.025 from
    the blocks' circles where the default keeps about 0.01, and the episodes still succeed."""
    env = make_env("block4", "b2b", image_size=None)
    medians = {}
    for clearance in (0.01, 0.025):
        gaps = [_first_approach_gap(env, PushOracle(env, clearance=clearance), seed)
                for seed in range(6)]
        medians[clearance] = float(np.median([g for g in gaps if g is not None]))
        solved = sum(_episode(env, PushOracle(env, clearance=clearance), seed)["success"]
                     for seed in range(4))
        assert solved >= 3, (clearance, solved)
    assert medians[0.025] > medians[0.01] + 0.01, medians
    assert medians[0.025] > 0.02, medians
    for bad in ("wide", -0.01, 0.2):
        with pytest.raises(ValueError, match=r"clearance must be a number of metres in \[0, 0.05\]"):
            PushOracle(env, clearance=bad)
