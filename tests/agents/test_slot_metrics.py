"""Slot-mask scores on hand-made label images: FG-ARI, mBO / mIoU, ownership, PSNR."""

import numpy as np
import pytest

from agents.slots import metrics


def _scene(t=3):
    true = np.zeros((t, 12, 12), dtype=np.uint8)
    true[:, 1:5, 1:5] = 1
    true[:, 6:11, 6:11] = 2
    true[:, 0:3, 8:12] = 255
    return true


def test_fg_ari_is_one_for_any_relabelling_and_ignores_the_background():
    true = _scene()
    pred = np.zeros_like(true, dtype=int)
    pred[true == 1], pred[true == 2], pred[true == 255] = 4, 0, 2
    pred[true == 0] = np.random.default_rng(0).integers(0, 6, (true == 0).sum())
    assert metrics.fg_ari(pred, true) == pytest.approx(1.0)
    assert metrics.fg_ari(pred, true, video=True) == pytest.approx(1.0)
    merged = pred.copy()
    merged[true == 2] = 4                      # two objects in one slot
    assert metrics.fg_ari(merged, true) < 0.6
    noisy = np.random.default_rng(1).integers(0, 6, true.shape)
    assert abs(metrics.fg_ari(noisy, true)) < 0.1


def test_video_ari_punishes_an_object_changing_slot():
    true = _scene()
    pred = np.zeros_like(true, dtype=int)
    pred[true == 1], pred[true == 2], pred[true == 255] = 1, 2, 3
    pred[1][true[1] == 2] = 5                  # object 2 swaps slot in frame 1
    assert metrics.fg_ari(pred, true) == pytest.approx(1.0)
    assert metrics.fg_ari(pred, true, video=True) < 0.9
    own = metrics.ownership(pred, true, 6)
    assert own == {1: True, 2: False, 255: True}


def test_best_overlap_and_matched_iou():
    true = _scene()
    pred = np.zeros_like(true, dtype=int)
    pred[true == 1], pred[true == 2], pred[true == 255] = 1, 2, 3
    assert metrics.best_overlap(pred, true, 6) == pytest.approx((1.0, 1.0))
    pred[true == 255] = 2                      # robot and object 2 share slot 2
    mbo, miou = metrics.best_overlap(pred, true, 6)
    assert mbo > miou
    own = metrics.ownership(pred, true, 6)
    assert own[1] and not own[2] and not own[255]


def test_psnr():
    a = np.zeros((4, 4))
    assert metrics.psnr(a, a) == float("inf")
    assert metrics.psnr(a, a + 0.1) == pytest.approx(20.0)
