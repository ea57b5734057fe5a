"""The agents' episode videos: every panel is labelled, and a frame with no observed or no
predicted slots shows the camera dimmed with the reason, not a black panel."""

from __future__ import annotations

import numpy as np

from agents.control.video import HEADER, side_by_side
from sandbox.registry import get_task


def test_panels_are_labelled_and_missing_ones_say_why():
    env = get_task("lt-block4-b2b").make_env(image_size=(180, 320))
    try:
        obs, _ = env.reset(seed=0)
    finally:
        env.close()
    frame = obs["rgb"]
    panel = np.full((90, 90, 3), 200, np.uint8)
    first, last = side_by_side([frame, frame], [panel, None], [None, panel])
    h, w = frame.shape[:2]
    assert first.shape == (h + HEADER, w + 2 * h, 3)
    header = first[:HEADER]
    for x0 in (0, w, w + h):                        # a title in every column's strip
        assert (header[:, x0:x0 + h] > 150).any()
    no_plan = first[HEADER:, w + h:]                # the first frame: nothing predicted yet
    assert 0 < no_plan.mean() < frame.mean() / 2 and (no_plan > 200).any()   # dim, with text
    not_seen = last[HEADER:, w:w + h]               # the last frame: not observed
    assert 0 < not_seen.mean() < frame.mean() / 2
