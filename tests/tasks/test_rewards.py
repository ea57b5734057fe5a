"""Task-family rewards on hand-placed board states: thresholds, resets, moving targets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tasks.language_table import instructions as lang
from tasks.language_table import rewards as R
from tasks.language_table.blocks import BLOCK_SETS
from tasks.language_table.board import SPAWN_X, SPAWN_Y, target_inside_bounds
from tasks.language_table.state import BoardState

BLOCK4 = BLOCK_SETS["block4"]
BLOCK8 = BLOCK_SETS["block8"]
FAR_EFFECTOR = np.array([0.5, 0.2])


def board(effector_target=FAR_EFFECTOR, **blocks: tuple[float, float]) -> BoardState:
    return BoardState(
        block_xy={name: np.array(xy, dtype=float) for name, xy in blocks.items()},
        effector_xy=np.array(effector_target, dtype=float),
        effector_target_xy=np.array(effector_target, dtype=float),
    )


def moved(state: BoardState, **blocks: tuple[float, float]) -> BoardState:
    xy = {k: v.copy() for k, v in state.block_xy.items()}
    xy.update({k: np.array(v, dtype=float) for k, v in blocks.items()})
    return BoardState(
        block_xy=xy,
        effector_xy=state.effector_xy.copy(),
        effector_target_xy=state.effector_target_xy.copy(),
    )


def reset_until(reward: R.Reward, state: BoardState, predicate, seeds=range(500)) -> int:
    """First seed whose successful reset satisfies ``predicate(reward)``."""
    for seed in seeds:
        if reward.reset(state, np.random.default_rng(seed)) and predicate(reward):
            return seed
    raise AssertionError("no seed produced the wanted task")


def random_layout(rng: np.random.Generator, blocks, spacing: float = 0.04) -> BoardState:
    placed: dict[str, np.ndarray] = {}
    for name in blocks:
        while True:
            xy = np.array([rng.uniform(*SPAWN_X), rng.uniform(*SPAWN_Y)])
            if all(np.linalg.norm(xy - p) > spacing for p in placed.values()):
                placed[name] = xy
                break
    eff = np.array([rng.uniform(*SPAWN_X), rng.uniform(*SPAWN_Y)])
    return BoardState(block_xy=placed, effector_xy=eff, effector_target_xy=eff.copy())


# --- registry -------------------------------------------------------------------------------


def test_registry_names():
    assert set(R.REWARDS) == {"b2b", "b2bR", "b2R", "b2abs", "separate", "point"}
    assert R.FAMILY_NAMES == {
        "b2b": "block2block",
        "b2bR": "block2block_relative_location",
        "b2R": "block2relativelocation",
        "b2abs": "block2absolutelocation",
        "separate": "separate_blocks",
        "point": "point2block",
    }
    for key, cls in R.REWARDS.items():
        assert cls.family == R.FAMILY_NAMES[key]
        assert issubclass(cls, R.Reward)


def test_success_before_reset_raises():
    with pytest.raises(RuntimeError):
        R.Block2Block().success(board(red_moon=(0.3, 0.0), blue_cube=(0.4, 0.0)))


@pytest.mark.parametrize("key", ["b2b", "b2bR", "separate"])
def test_two_block_families_reject_a_single_block(key):
    with pytest.raises(ValueError):
        R.REWARDS[key]().reset(board(green_star=(0.3, 0.0)), np.random.default_rng(0))


# --- block2block ----------------------------------------------------------------------------


def _b2b(seed_state):
    reward = R.Block2Block()
    assert reward.reset(seed_state, np.random.default_rng(0))
    return reward


@pytest.mark.parametrize("gap, expected", [(0.0499, True), (0.0501, False)])
def test_block2block_threshold(gap, expected):
    start = board(red_moon=(0.3, -0.1), blue_cube=(0.3, 0.1))
    reward = _b2b(start)
    a, b = reward.start_block, reward.target_block
    state = moved(start, **{a: (0.35, 0.0), b: (0.35, gap)})
    assert reward.success(state) is expected


def test_block2block_is_symmetric_and_target_moves():
    start = board(red_moon=(0.3, -0.1), blue_cube=(0.3, 0.1))
    reward = _b2b(start)
    a, b = reward.start_block, reward.target_block
    # Moving the *target* block onto the start block also succeeds.
    assert reward.success(moved(start, **{b: start.xy(a) + [0.0, 0.03]}))
    later = moved(start, **{b: (0.45, 0.05)})
    g = reward.goal(later)
    assert g.block == a and g.kind == "push"
    np.testing.assert_allclose(g.target_xy, [0.45, 0.05])
    assert reward.info()["target_xy"] == [0.45, 0.05]


@pytest.mark.parametrize("gap", [0.0499, 0.0501, 0.2])
def test_goal_distance_is_what_the_threshold_applies_to(gap):
    start = board(red_moon=(0.3, -0.1), blue_cube=(0.3, 0.1))
    reward = _b2b(start)
    a, b = reward.start_block, reward.target_block
    state = moved(start, **{a: (0.35, 0.0), b: (0.35, gap)})
    assert reward.goal_distance(state) == pytest.approx(gap)
    assert reward.success(state) is (reward.goal_distance(state) < R.TARGET_BLOCK_DISTANCE)
    # block2relativelocation: the block from the target fixed at reset
    b2r = R.Block2RelativeLocation()
    assert b2r.reset(start, np.random.default_rng(0))
    there = moved(start, **{b2r.block: b2r.target_xy + [0.0, gap]})
    assert b2r.goal_distance(there) == pytest.approx(gap)
    # point2block: the effector *target* from the block, not the observed effector
    reward = R.Point2Block()
    start = board(effector_target=(0.45, 0.2), red_moon=(0.3, 0.0))
    assert reward.reset(start, np.random.default_rng(0))
    state = BoardState(block_xy=start.block_xy, effector_xy=np.array([0.5, 0.2]),
                       effector_target_xy=np.array([0.3, gap]))
    assert reward.goal_distance(state) == pytest.approx(gap)


@pytest.mark.parametrize("gap, ok", [(0.0599, False), (0.0601, True)])
def test_block2block_reset_needs_060_apart(gap, ok):
    state = board(red_moon=(0.35, 0.0), blue_cube=(0.35, gap))
    assert R.Block2Block().reset(state, np.random.default_rng(1)) is ok


def test_block2block_reset_gives_up_after_eleven_draws():
    # Only the (red, yellow) pair is >= 0.06 apart: 1 pair in 6 per draw.
    state = board(
        red_moon=(0.30, 0.0), blue_cube=(0.30, 0.05), green_star=(0.33, 0.03),
        yellow_pentagon=(0.34, 0.08),
    )
    first_good = []
    for seed in range(400):
        rng = np.random.default_rng(seed)
        draws = [
            set(map(str, rng.choice(state.blocks_on_table, 2, replace=False)))
            == {"red_moon", "yellow_pentagon"}
            for _ in range(12)
        ]
        first = draws.index(True) + 1 if any(draws) else 13
        ok = R.Block2Block().reset(state, np.random.default_rng(seed))
        assert ok is (first <= 11), (seed, first)
        first_good.append(first)
    # The seeds exercise both sides of the cap, including the 11th (last allowed) draw.
    assert 11 in first_good and max(first_good) > 11


# --- block2relativelocation -----------------------------------------------------------------


def test_block2relativelocation_target_offsets():
    state = board(red_moon=(0.375, 0.0), blue_cube=(0.3, 0.15))
    reward = R.Block2RelativeLocation()
    seen = set()
    for seed in range(200):
        assert reward.reset(state, np.random.default_rng(seed))
        offset = reward.target_xy - state.xy(reward.block)
        mag = R.B2R_MAGNITUDES[reward.distance_mode]
        assert np.linalg.norm(offset) == pytest.approx(mag)
        signs = R.DIRECTION_SIGNS[reward.direction]
        np.testing.assert_allclose(np.sign(offset), np.sign(signs))
        seen.add((reward.direction, reward.distance_mode))
    assert len({d for d, _ in seen}) >= 6


def test_block2relativelocation_diagonal_is_unit_length():
    np.testing.assert_allclose(R.B2R_DIRECTIONS["diagonal_down_left"], [0.70710678, -0.70710678])
    np.testing.assert_allclose(R.B2R_DIRECTIONS["up"], [-1.0, 0.0])


@pytest.mark.parametrize("miss, expected", [(0.0999, True), (0.1001, False)])
def test_block2relativelocation_threshold_and_fixed_target(miss, expected):
    start = board(red_moon=(0.375, 0.0))
    reward = R.Block2RelativeLocation()
    assert reward.reset(start, np.random.default_rng(4))
    target = reward.target_xy.copy()
    state = moved(start, red_moon=target + [miss, 0.0])
    assert reward.success(state) is expected
    np.testing.assert_array_equal(reward.goal(state).target_xy, target)  # does not move


def test_block2relativelocation_reset_fails_when_no_target_fits():
    # Outside the spawn region every near/far target leaves the bounds.
    assert not R.Block2RelativeLocation().reset(
        board(red_moon=(0.375, 0.5)), np.random.default_rng(0)
    )


def test_block2relativelocation_respects_bounds():
    # Near the top-left corner only down/right-ish targets stay inside.
    state = board(red_moon=(0.24, -0.21))
    reward = R.Block2RelativeLocation()
    for seed in range(50):
        assert reward.reset(state, np.random.default_rng(seed))
        assert "up" not in reward.direction and "left" not in reward.direction


def test_block2relativelocation_draw_order():
    # The reward draws block, direction (sorted keys), magnitude (sorted keys), then the text.
    state = board(red_moon=(0.375, 0.0), blue_cube=(0.30, -0.05))
    blocks = state.blocks_on_table
    checked = 0
    for seed in range(100):
        rng = np.random.default_rng(seed)
        block = str(rng.choice(blocks))
        direction = str(rng.choice(sorted(R.B2R_DIRECTIONS)))
        mode = str(rng.choice(["far", "near"]))
        target = state.xy(block) + R.B2R_DIRECTIONS[direction] * R.B2R_MAGNITUDES[mode]
        if not target_inside_bounds(target):
            continue  # the reward would retry
        text = lang.sample_block2relativelocation(rng, block, direction, mode, blocks)
        reward = R.Block2RelativeLocation()
        assert reward.reset(state, np.random.default_rng(seed))
        assert (reward.block, reward.direction, reward.distance_mode) == (block, direction, mode)
        assert reward.instruction == text
        checked += 1
    assert checked > 20


# --- block2absolutelocation -----------------------------------------------------------------


def test_absolute_locations():
    np.testing.assert_allclose(R.ABSOLUTE_LOCATIONS["top"], [0.125, 0.0])
    np.testing.assert_allclose(R.ABSOLUTE_LOCATIONS["center"], [0.35, 0.0])
    np.testing.assert_allclose(R.ABSOLUTE_LOCATIONS["bottom_left"], [0.575, -0.3048])
    np.testing.assert_allclose(R.ABSOLUTE_LOCATIONS["top_right"], [0.125, 0.3048])


@pytest.mark.parametrize(
    "location, miss, expected",
    [
        ("center", 0.0999, True),
        ("center", 0.1001, False),
        ("bottom", 0.1149, True),
        ("bottom", 0.1151, False),
        ("top_left", 0.1149, True),
        ("top_left", 0.1151, False),
    ],
)
def test_block2absolutelocation_thresholds(location, miss, expected):
    start = board(red_moon=(0.3, 0.15), blue_cube=(0.45, -0.15))
    reward = R.Block2AbsoluteLocation()
    reset_until(reward, start, lambda r: r.location == location)
    target = R.ABSOLUTE_LOCATIONS[location]
    np.testing.assert_array_equal(reward.goal(start).target_xy, target)
    direction = np.array([0.6, 0.8])
    state = moved(start, **{reward.block: target + miss * direction})
    assert reward.success(state) is expected


def test_block2absolutelocation_draw_order():
    state = board(red_moon=(0.3, 0.1), blue_cube=(0.45, -0.1))
    for seed in range(30):
        rng = np.random.default_rng(seed)
        block = str(rng.choice(state.blocks_on_table))
        location = str(rng.choice(sorted(R.ABSOLUTE_LOCATIONS)))
        text = lang.sample_block2absolutelocation(rng, block, location, state.blocks_on_table)
        reward = R.Block2AbsoluteLocation()
        reward.reset(state, np.random.default_rng(seed))
        assert (reward.block, reward.location, reward.instruction) == (block, location, text)


def test_block2absolutelocation_rejects_solved_start():
    state = board(red_moon=(0.35, 0.0))
    outcomes = []
    for seed in range(100):
        reward = R.Block2AbsoluteLocation()
        ok = reward.reset(state, np.random.default_rng(seed))
        assert ok is (reward.location != "center")
        outcomes.append(ok)
    assert any(outcomes) and not all(outcomes)


# --- block2block_relative_location ----------------------------------------------------------


def _b2br(direction: str, a="red_moon", b="blue_cube"):
    start = board(**{a: (0.3, -0.15), b: (0.4, 0.05)})
    reward = R.Block2BlockRelativeLocation()
    reset_until(
        reward,
        start,
        lambda r: (r.block, r.target_block, r.direction) == (a, b, direction),
        seeds=range(2000),
    )
    return reward, start


def test_b2br_offsets_are_not_normalised():
    np.testing.assert_allclose(R.b2br_offset("down"), [0.08, 0.0])
    np.testing.assert_allclose(R.b2br_offset("left"), [0.0, -0.08])
    np.testing.assert_allclose(R.b2br_offset("diagonal_up_right"), [-0.04, 0.04])


@pytest.mark.parametrize(
    "where, expected",
    [
        ("exact", True),
        ("side_of_half_point_in", True),
        ("side_of_half_point_out", False),
        ("beyond_max_in", True),
        ("beyond_max_out", False),
        ("before_min_out", False),
        ("side_of_fourth_point_in", True),
        ("side_of_ninth_point_in", True),
    ],
)
def test_b2br_line_success(where, expected):
    reward, start = _b2br("right")
    b = start.xy("blue_cube")
    off = R.b2br_offset("right")  # (0, 0.08)
    unit, perp = np.array([0.0, 1.0]), np.array([1.0, 0.0])
    a = {
        "exact": b + off,
        "side_of_half_point_in": b + 0.5 * off + 0.0399 * perp,
        "side_of_half_point_out": b + 0.5 * off + 0.0401 * perp,
        "beyond_max_in": b + 1.1 * off + 0.0399 * unit,
        "beyond_max_out": b + 1.1 * off + 0.0401 * unit,
        "before_min_out": b + 0.5 * off - 0.0401 * unit,
        # Points are linspace(0.5, 1.1, 10): t = 0.7 and 1.0333 are the 4th and 9th.
        "side_of_fourth_point_in": b + 0.7 * off + 0.039 * perp,
        "side_of_ninth_point_in": b + (0.5 + 8 * 0.6 / 9) * off - 0.039 * perp,
    }[where]
    assert reward.success(moved(start, red_moon=a)) is expected


@pytest.mark.parametrize("drag, expected", [(0.0499, True), (0.0501, False)])
def test_b2br_drag_rule(drag, expected):
    reward, start = _b2br("diagonal_down_left")
    b_now = start.xy("blue_cube") + drag * np.array([0.6, -0.8])
    state = moved(start, blue_cube=b_now, red_moon=b_now + R.b2br_offset("diagonal_down_left"))
    assert reward.dragged(state) is (not expected)
    assert reward.success(state) is expected


def test_b2br_target_moves_with_b():
    reward, start = _b2br("up")
    b_now = start.xy("blue_cube") + [0.02, -0.01]
    state = moved(start, blue_cube=b_now)
    g = reward.goal(state)
    assert g.block == "red_moon" and g.kind == "push"
    np.testing.assert_allclose(g.target_xy, b_now + [-0.08, 0.0])
    np.testing.assert_allclose(reward.info()["target_xy"], b_now + [-0.08, 0.0])
    # A stays at the old target while B moves 0.045 sideways (not dragged): off the line.
    old_target = start.xy("blue_cube") + [-0.08, 0.0]
    far = moved(start, blue_cube=start.xy("blue_cube") + [0.0, 0.045], red_moon=old_target)
    assert not reward.success(far)
    assert reward.success(moved(far, red_moon=far.xy("blue_cube") + [-0.08, 0.0]))


def test_b2br_draw_order_uses_unsorted_directions():
    assert R.B2BR_DIRECTIONS[:5] == ("up", "down", "left", "right", "diagonal_up_left")
    # Every B + offset stays inside the bounds, so the first draw is always kept.
    state = board(red_moon=(0.33, -0.1), blue_cube=(0.42, 0.1), green_star=(0.37, 0.0))
    blocks = state.blocks_on_table
    for seed in range(40):
        rng = np.random.default_rng(seed)
        a, b = map(str, rng.choice(blocks, 2, replace=False))
        direction = str(rng.choice(list(R.B2BR_DIRECTIONS)))
        text = lang.sample_block2block_relative_location(rng, a, b, direction, blocks)
        reward = R.Block2BlockRelativeLocation()
        assert reward.reset(state, np.random.default_rng(seed))
        assert (reward.block, reward.target_block, reward.direction) == (a, b, direction)
        assert reward.instruction == text


def test_b2br_rejects_solved_start():
    # red is exactly 'below' blue, i.e. blue is exactly 'above' red.
    state = board(red_moon=(0.40, 0.0), blue_cube=(0.32, 0.0))
    outcomes = []
    for seed in range(300):
        reward = R.Block2BlockRelativeLocation()
        ok = reward.reset(state, np.random.default_rng(seed))
        task = (reward.block, reward.target_block, reward.direction)
        solved = task in {("red_moon", "blue_cube", "down"), ("blue_cube", "red_moon", "up")}
        assert ok is (not solved)
        outcomes.append(ok)
    assert any(outcomes) and not all(outcomes)


def test_b2br_reset_fails_when_no_target_fits():
    state = board(red_moon=(0.375, 0.6), blue_cube=(0.375, -0.6))
    assert not R.Block2BlockRelativeLocation().reset(state, np.random.default_rng(0))


# --- separate_blocks ------------------------------------------------------------------------


def test_separate_grouping_and_target_geometry():
    # yellow's neighbours are 0.05 (green) and 0.06 (blue) away, mean 0.055; blue's and
    # green's means are larger (0.069, 0.064); red is alone.
    state = board(
        red_moon=(0.25, -0.2),
        blue_cube=(0.35, 0.06),
        green_star=(0.40, 0.0),
        yellow_pentagon=(0.35, 0.0),
    )
    push, avoid = R.blocks_to_separate(state)
    assert push == "yellow_pentagon"
    assert avoid == ["green_star", "blue_cube"]  # nearest first, not by name
    centroid = np.array([0.375, 0.03])
    away = np.array([0.35, 0.0]) - centroid
    expected = centroid + 0.1 * away / np.linalg.norm(away)
    np.testing.assert_allclose(R.separate_target(state, push, avoid), expected, atol=1e-6)

    reward = R.SeparateBlocks()
    assert reward.reset(state, np.random.default_rng(0))
    assert reward.block == "yellow_pentagon" and reward.avoid_blocks == avoid
    endings = {
        f"{x} and {y}"
        for x in lang.block_synonyms("green_star", state.blocks_on_table)
        for y in lang.block_synonyms("blue_cube", state.blocks_on_table)
    }
    assert reward.instruction.endswith(tuple(f" the {e}" for e in endings)), reward.instruction
    np.testing.assert_allclose(reward.goal(state).target_xy, expected, atol=1e-6)


@pytest.mark.parametrize("gap, push, avoid", [
    (0.0799, "blue_cube", ["red_moon"]),  # green joins red: red's mean rises to 0.065
    (0.0801, "red_moon", ["blue_cube"]),  # green is not joined: red/blue tie, first wins
])
def test_separate_joined_threshold(gap, push, avoid):
    state = board(red_moon=(0.35, 0.0), blue_cube=(0.35, 0.05), green_star=(0.35, -gap))
    assert R.blocks_to_separate(state) == (push, avoid)


@pytest.mark.parametrize(
    "dist_from_centroid, expected",
    [(0.0749, False), (0.0751, True), (0.1, True), (0.1249, True), (0.1251, False)],
)
def test_separate_success_band(dist_from_centroid, expected):
    start = board(red_moon=(0.35, 0.0), blue_cube=(0.35, 0.04))
    reward = R.SeparateBlocks()
    assert reward.reset(start, np.random.default_rng(0))
    assert reward.block == "red_moon" and reward.avoid_blocks == ["blue_cube"]
    state = moved(start, red_moon=(0.35, 0.04 - dist_from_centroid))
    assert reward.success(state) is expected


def test_separate_target_is_recomputed():
    start = board(red_moon=(0.35, 0.0), blue_cube=(0.35, 0.04))
    reward = R.SeparateBlocks()
    assert reward.reset(start, np.random.default_rng(0))
    np.testing.assert_allclose(reward.goal(start).target_xy, [0.35, -0.06], atol=1e-6)
    later = moved(start, blue_cube=(0.43, 0.0))  # avoid block moved: target follows it
    np.testing.assert_allclose(reward.goal(later).target_xy, [0.33, 0.0], atol=1e-6)
    assert reward.success(moved(later, red_moon=(0.33, 0.0)))
    np.testing.assert_allclose(reward.info()["target_xy"], [0.33, 0.0], atol=1e-6)


@pytest.mark.parametrize(
    "gap, ok", [(0.0801, False), (0.0790, False), (0.0749, True), (0.05, True)]
)
def test_separate_reset_rejects_unjoined_and_solved(gap, ok):
    # > 0.08: nothing to separate; in (0.075, 0.08): joined but already solved (our deviation).
    state = board(red_moon=(0.35, 0.0), blue_cube=(0.35, gap))
    assert R.SeparateBlocks().reset(state, np.random.default_rng(0)) is ok


def test_separate_reset_rejects_out_of_bounds_target():
    # Tie on mean distance: the first block is pushed, toward the near edge (x 0.18 < 0.23).
    assert not R.SeparateBlocks().reset(
        board(red_moon=(0.24, 0.0), blue_cube=(0.28, 0.0)), np.random.default_rng(0)
    )
    assert R.SeparateBlocks().reset(
        board(blue_cube=(0.28, 0.0), red_moon=(0.24, 0.0)), np.random.default_rng(0)
    )


def test_separate_all_others_joined_never_says_rest():
    state = board(
        red_moon=(0.35, 0.0),
        blue_cube=(0.35, 0.045),
        green_star=(0.395, 0.0),
        yellow_pentagon=(0.35, -0.045),
    )
    texts = set()
    for seed in range(60):
        reward = R.SeparateBlocks()
        assert reward.reset(state, np.random.default_rng(seed))
        assert reward.block == "red_moon" and len(reward.avoid_blocks) == 3
        assert "rest" not in reward.instruction.split(" ")
        texts.add(reward.instruction)
    assert any(", and " in t for t in texts)
    assert any(t.endswith(("group", "clump", "blocks")) for t in texts)


# --- point2block ----------------------------------------------------------------------------


@pytest.mark.parametrize("gap, expected", [(0.0499, True), (0.0501, False)])
def test_point2block_threshold_uses_effector_target(gap, expected):
    start = board(effector_target=(0.45, 0.2), red_moon=(0.3, 0.0))
    reward = R.Point2Block()
    assert reward.reset(start, np.random.default_rng(0))
    at = np.array([0.3, gap])
    state = BoardState(
        block_xy=start.block_xy,
        effector_xy=np.array([0.5, 0.2]),  # the observed effector does not count
        effector_target_xy=at,
    )
    assert reward.success(state) is expected
    g = reward.goal(state)
    assert g.block is None and g.kind == "point"
    np.testing.assert_allclose(g.target_xy, [0.3, 0.0])


@pytest.mark.parametrize("gap, ok", [(0.0599, False), (0.0601, True)])
def test_point2block_reset_needs_block_away_from_effector(gap, ok):
    state = board(effector_target=(0.35, 0.0), red_moon=(0.35, gap), blue_cube=(0.35, -gap))
    assert R.Point2Block().reset(state, np.random.default_rng(0)) is ok


# --- all families ---------------------------------------------------------------------------


def _successful_resets(key: str, blocks, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(20 * n):
        state = random_layout(rng, blocks)
        reward = R.REWARDS[key]()
        if reward.reset(state, rng):
            out.append((reward, state))
            if len(out) == n:
                break
    return out


@pytest.mark.parametrize("key", sorted(R.REWARDS))
@pytest.mark.parametrize("mode", ["block4", "block8"])
def test_runtime_instructions_stay_in_family_vocabulary(key, mode):
    blocks = BLOCK_SETS[mode]
    vocab = lang.family_vocabulary(key, blocks)
    done = _successful_resets(key, blocks, 150)
    assert len(done) == 150
    words = set()
    for reward, state in done:
        used = set(reward.instruction.split(" "))
        assert used <= vocab, (reward.instruction, used - vocab)
        words |= used
        assert not reward.success(state)  # solved starts are rejected
        json.dumps(reward.info())
        assert reward.info()["family"] == R.FAMILY_NAMES[key]
    if mode == "block4":
        assert "block" in words  # short synonyms are used at runtime
    else:
        assert "block" not in words  # BLOCK_8 has no unique colours
    if key == "b2abs":
        assert "put" in words
    if key == "b2bR":
        assert "bring" not in words


@pytest.mark.parametrize("key", sorted(R.REWARDS))
def test_reset_is_deterministic_for_a_seed(key):
    layouts = [s for _, s in _successful_resets(key, BLOCK8, 5, seed=3)]
    instructions = set()
    for state in layouts:
        for seed in (0, 1, 2, 3, 4, 5):
            a, b = R.REWARDS[key](), R.REWARDS[key]()
            ok_a = a.reset(state, np.random.default_rng(seed))
            ok_b = b.reset(state, np.random.default_rng(seed))
            assert ok_a == ok_b
            if ok_a:
                assert a.instruction == b.instruction
                assert a.info() == b.info()
                instructions.add(a.instruction)
    assert len(instructions) > 3  # different seeds give different tasks
