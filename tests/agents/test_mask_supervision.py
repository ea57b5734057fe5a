"""Mask supervision: Hungarian matching of slots to objects, a loss that is zero only for a
perfect prediction, and an unchanged unsupervised loss with the switch off."""

import numpy as np
import pytest
import torch

from agents.slots.mask_loss import (centre_slots, class_targets, clip_classes, dice_to_targets,
                                    fixed_slots, grouped, kl_to_targets, mask_supervision_loss,
                                    match_slots)
from agents.slots.model import SlotModel
from sandbox.render import ROBOT_LABEL


def _labels(t=3, h=8, w=10):
    lab = torch.zeros(1, t, h, w, dtype=torch.uint8)
    lab[0, :, 0:3, 0:3] = 1
    lab[0, :, 4:8, 5:9] = 2
    lab[0, :, 0:2, 6:10] = ROBOT_LABEL
    lab[0, 1:, 0:3, 0:3] = 0               # object 1 leaves the view after frame 0
    return lab


def _perfect_masks(labels, slot_of, num_slots):
    """One-hot slot masks that put object label v in slot ``slot_of[v]`` (background in the
    remaining slot ``slot_of[0]``)."""
    b, t, h, w = labels.shape
    m = torch.zeros(b, t, num_slots, h * w)
    flat = labels.flatten(-2)
    for v, s in slot_of.items():
        m[:, :, s] += (flat == v).float()
    return m


def test_matching_assigns_a_permuted_set_of_masks_back_to_the_right_slots():
    labels = _labels()
    classes = clip_classes(labels)
    assert classes == [[1, 2, ROBOT_LABEL]]
    for seed in range(5):
        perm = np.random.default_rng(seed).permutation(5)
        slot_of = {0: int(perm[0]), 1: int(perm[1]), 2: int(perm[2]), ROBOT_LABEL: int(perm[3])}
        masks = 0.9 * _perfect_masks(labels, slot_of, 5) + 0.1 / 5
        targets = class_targets(labels, (8, 10), classes)
        assign = match_slots([masks], targets, classes, 5)[0]
        assert assign.tolist() == [slot_of[1], slot_of[2], slot_of[ROBOT_LABEL]]


def test_matching_is_one_slot_per_object_over_the_whole_clip():
    # frame 0 suggests slot 3 for object 2, frames 1-2 suggest slot 4: the clip sum decides once
    labels = _labels()
    m = _perfect_masks(labels, {0: 0, 1: 1, 2: 4, ROBOT_LABEL: 2}, 5)
    m[:, 0] = _perfect_masks(labels[:, :1], {0: 0, 1: 1, 2: 3, ROBOT_LABEL: 2}, 5)[:, 0]
    classes = clip_classes(labels)
    assign = match_slots([0.9 * m + 0.02], class_targets(labels, (8, 10), classes), classes, 5)
    assert assign[0].tolist() == [1, 4, 2]


def test_loss_is_zero_for_a_perfect_prediction_and_positive_otherwise():
    labels = _labels()
    slot_of = {0: 3, 1: 0, 2: 4, ROBOT_LABEL: 1}
    perfect = _perfect_masks(labels, slot_of, 5)
    # background split over two slots is still perfect: leftover slots share the background
    split = perfect.clone()
    bg = split[:, :, 3].clone()
    split[:, :, 3], split[:, :, 2] = 0.5 * bg, 0.5 * bg
    for masks in (perfect, split):
        loss = mask_supervision_loss(masks, labels, (8, 10), None, 5)
        assert float(loss) == pytest.approx(0.0, abs=1e-6)
        assert float(mask_supervision_loss(masks, labels, (8, 10), masks, 5)) == \
            pytest.approx(0.0, abs=1e-6)
    wrong = perfect.clone()
    wrong[:, :, [0, 4]] = wrong[:, :, [4, 0]] * 0.7 + 0.3 * wrong[:, :, [0, 4]]
    assert float(mask_supervision_loss(wrong, labels, (8, 10), None, 5)) > 0.05
    uniform = torch.full_like(perfect, 0.2)
    assert float(mask_supervision_loss(uniform, labels, (8, 10), None, 5)) > 0.5
    # a coarser grid uses area fractions; a prediction equal to them is still perfect
    targets = class_targets(labels, (4, 5), clip_classes(labels))
    pred = grouped(targets.new_zeros(1, 3, 5, 20), [np.zeros(0, int)], 4)
    assert targets.shape == (1, 3, 4, 20)
    assert float(kl_to_targets(targets, targets)) == pytest.approx(0.0, abs=1e-7)
    assert pred.shape == (1, 3, 4, 20)


def test_too_few_slots_is_a_clear_error():
    labels = _labels()
    masks = torch.full((1, 3, 3, 80), 1 / 3)
    with pytest.raises(ValueError, match="3 objects in a clip need at least 4 slots"):
        mask_supervision_loss(masks, labels, (8, 10), None, 3)


def test_with_the_switch_off_the_loss_equals_the_unsupervised_one(tiny_slots):
    frames = torch.randint(0, 256, (2, 3, 3, 40, 48), dtype=torch.uint8)
    labels = torch.zeros(2, 3, 40, 48, dtype=torch.uint8)
    labels[:, :, 10:20, 10:20] = 1
    off = tiny_slots.with_(mask_supervision=False)
    torch.manual_seed(0)
    model = SlotModel(off)
    plain = model(frames, generator=torch.Generator().manual_seed(0))
    with_labels = model(frames, labels, generator=torch.Generator().manual_seed(0))
    assert torch.equal(plain["loss"], with_labels["loss"])
    assert torch.equal(plain["loss"], plain["image_loss"]) and "mask_loss" not in plain
    # the same weights with the switch on add exactly the mask term
    torch.manual_seed(0)
    on = SlotModel(tiny_slots)
    on.load_state_dict(model.state_dict())
    sup = on(frames, labels, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(sup["loss"], plain["loss"] + sup["mask_loss"])
    assert float(sup["mask_loss"].detach()) > 0
    with pytest.raises(ValueError, match="ground-truth labels"):
        on(frames, generator=torch.Generator().manual_seed(0))
    # encode never takes labels: nothing privileged enters it
    import inspect

    assert "labels" not in inspect.signature(SlotModel.encode).parameters


def test_fixed_order_puts_label_v_in_slot_v_and_the_robot_last():
    labels = _labels()
    assert fixed_slots(clip_classes(labels), 6)[0].tolist() == [1, 2, 5]
    perfect = _perfect_masks(labels, {0: 0, 1: 1, 2: 2, ROBOT_LABEL: 5}, 6)
    assert float(mask_supervision_loss(perfect, labels, (8, 10), None, 6, order="label")) \
        == pytest.approx(0.0, abs=1e-6)
    swapped = _perfect_masks(labels, {0: 0, 1: 2, 2: 1, ROBOT_LABEL: 5}, 6)
    # Hungarian forgives a permutation, the fixed order does not
    assert float(mask_supervision_loss(swapped, labels, (8, 10), None, 6)) == \
        pytest.approx(0.0, abs=1e-6)
    assert float(mask_supervision_loss(swapped, labels, (8, 10), None, 6, order="label")) > 1
    with pytest.raises(ValueError, match="labels below 2"):
        fixed_slots(clip_classes(labels), 3)


def test_centre_order_gives_each_object_the_slot_whose_centre_is_nearest():
    labels = _labels()                        # object 1 at (0.19, 0.15), object 2 at (0.75, 0.7)
    centres = torch.zeros(1, 3, 6, 2)
    centres[..., :] = torch.tensor([0.5, 0.5])
    centres[0, :, 3] = torch.tensor([0.8, 0.7])       # slot 3 looks where object 2 is
    centres[0, :, 1] = torch.tensor([0.1, 0.1])       # slot 1 near object 1
    centres[0, :, 5] = torch.tensor([0.75, 0.7])      # the robot's slot is never an object's
    assert centre_slots(centres, labels, clip_classes(labels), 6)[0].tolist() == [1, 3, 5]
    right = _perfect_masks(labels, {0: 0, 1: 1, 2: 3, ROBOT_LABEL: 5}, 6)
    wrong = _perfect_masks(labels, {0: 0, 1: 3, 2: 1, ROBOT_LABEL: 5}, 6)
    loss = lambda m: float(mask_supervision_loss(m, labels, (8, 10), None, 6, "centre", centres))
    assert loss(right) == pytest.approx(0.0, abs=1e-6) and loss(wrong) > 1
    with pytest.raises(ValueError, match="needs the slot centres"):
        mask_supervision_loss(right, labels, (8, 10), None, 6, "centre")
    with pytest.raises(ValueError, match="valid: matched, label, centre"):
        mask_supervision_loss(right, labels, (8, 10), None, 6, "nearest")
    with pytest.raises(ValueError, match="at least 4 slots"):
        centre_slots(centres[:, :, :3], labels, clip_classes(labels), 3)


def test_dice_weighs_a_small_object_like_a_large_one():
    labels = torch.zeros(1, 1, 10, 10, dtype=torch.uint8)
    labels[0, 0, :8, :8] = 1                    # 64 cells
    labels[0, 0, 9, 9] = 2                      # 1 cell
    classes = clip_classes(labels)
    targets = class_targets(labels, (10, 10), classes)
    miss_small = targets.clone()
    miss_small[:, :, 0] += miss_small[:, :, 2]
    miss_small[:, :, 2] = 0
    miss_large = targets.clone()
    miss_large[:, :, 0] += miss_large[:, :, 1]
    miss_large[:, :, 1] = 0
    assert float(dice_to_targets(targets, targets)) == pytest.approx(0.0, abs=1e-6)
    assert float(dice_to_targets(targets, miss_small)) == pytest.approx(
        float(dice_to_targets(targets, miss_large)))
    assert float(kl_to_targets(targets, miss_small.clamp_min(1e-3))) < \
        float(kl_to_targets(targets, miss_large.clamp_min(1e-3)))


def test_centre_loss_is_zero_at_the_centroids_and_grows_away_from_them():
    from agents.slots.mask_loss import centre_loss, object_centroids

    labels = torch.zeros(1, 2, 10, 10, dtype=torch.uint8)
    labels[0, :, 0:2, 0:2] = 1                    # centroid (0.1, 0.1)
    labels[0, 1, 6:10, 4:6] = 2                   # visible in frame 1 only: (0.8, 0.5)
    classes = clip_classes(labels)
    cent, seen = object_centroids(labels, classes)
    assert torch.allclose(cent[0, 0, 0], torch.tensor([0.1, 0.1]))
    assert torch.allclose(cent[0, 1, 1], torch.tensor([0.8, 0.5]))
    assert seen[0].tolist() == [[True, False], [True, True]]
    assign = [np.array([2, 0])]
    centres = torch.zeros(1, 2, 3, 2)
    centres[0, :, 2] = torch.tensor([0.1, 0.1])
    centres[0, 1, 0] = torch.tensor([0.8, 0.5])
    assert float(centre_loss(centres, labels, classes, assign)) == pytest.approx(0.0, abs=1e-7)
    centres[0, 1, 0] = torch.tensor([0.5, 0.5])
    assert float(centre_loss(centres, labels, classes, assign)) == pytest.approx(0.09 / 3)
