import numpy as np

from tasks.language_table.blocks import footprint_polygon
from tasks.language_table.spawn import SpawnRule, polygons_overlap, sample_layout

SQUARE = np.array([[-0.02, -0.02], [0.02, -0.02], [0.02, 0.02], [-0.02, 0.02]])


def test_overlap_at_the_boundary():
    assert polygons_overlap(SQUARE, SQUARE + [0.039, 0.0])
    assert not polygons_overlap(SQUARE, SQUARE + [0.041, 0.0])
    assert polygons_overlap(SQUARE, SQUARE + [0.041, 0.0], clearance=0.002)
    # Diagonal squares whose bounding circles overlap but bodies do not.
    assert not polygons_overlap(SQUARE, SQUARE + [0.041, 0.041])


def test_layout_respects_clearance_and_effector_distance():
    rule = SpawnRule(x_range=(0.23, 0.52), y_range=(-0.2248, 0.2248))
    names = ["red_moon", "red_pentagon", "blue_moon", "blue_cube", "green_cube", "green_star",
             "yellow_star", "yellow_pentagon"]
    rng = np.random.default_rng(0)
    effector = np.array([0.3, 0.0])
    for _ in range(20):
        layout = sample_layout({n: footprint_polygon(n) for n in names}, effector, rule, rng)
        if layout is None:
            continue
        for n, (xy, _) in layout.items():
            assert np.linalg.norm(xy - effector) > 0.06
        c = lambda n: footprint_polygon(n) @ np.array(  # noqa: E731
            [[np.cos(layout[n][1]), np.sin(layout[n][1])],
             [-np.sin(layout[n][1]), np.cos(layout[n][1])]]) + layout[n][0]
        for i, a in enumerate(names):
            for b in names[:i]:
                assert not polygons_overlap(c(a), c(b), 0.002)


def test_impossible_layout_returns_none():
    rule = SpawnRule(x_range=(0.3, 0.31), y_range=(0.0, 0.01))
    rng = np.random.default_rng(0)
    assert sample_layout({"red_moon": SQUARE, "blue_cube": SQUARE}, np.zeros(2), rule, rng) is None
