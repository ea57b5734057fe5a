"""Ground-truth mask supervision for slot models (training only; ``encode`` never sees masks).

Per clip, the objects present in any frame (labels 1..n and the robot, ``ROBOT_LABEL``) are
matched to slots by the Hungarian algorithm on the clip-summed cross-entropy, so an object keeps
one slot across the clip; the slots left over together explain the background. The loss is the
KL divergence, per location of the encoder grid, from the ground-truth class distribution (the
area fraction of each object in the cell) to the slots' masks grouped that way, plus a soft Dice
term per object (small blocks weigh as much as the board): zero exactly when the grouped masks
equal the targets, positive otherwise. Applied to the decoder's alpha masks and
optionally to Slot Attention's weights (every iteration), with the same matching. For a
warm-up, with per-slot learned initial slots, another order can replace the matching: the fixed
order label v -> slot v (``order="label"``), which gives every slot a consistent target from the
first step where random matchings of still-identical slots first teach the model to output
uniform masks; or the Hungarian matching of a slot-relative decoder's centres to the objects'
centroids (``order="centre"``), for scenes whose labels mean nothing fixed (CLIPort numbers its
objects in the order they were placed, with colours drawn per episode): each slot is given the
object nearest to where it already looks.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment

from sandbox.render import ROBOT_LABEL

EPS = 1e-8


def clip_classes(labels: torch.Tensor) -> list[list[int]]:
    """Per clip of (B, T, H, W) labels: the foreground label values present, sorted."""
    return [[int(v) for v in torch.unique(lab) if int(v) != 0] for lab in labels]


def class_targets(labels: torch.Tensor, grid: tuple[int, int], classes: list[list[int]],
                  ) -> torch.Tensor:
    """(B, T, H, W) labels -> (B, T, K, L) area fractions on the grid; class 0 is background,
    class j + 1 is ``classes[b][j]``; absent classes are zero."""
    b, t = labels.shape[:2]
    k = 1 + max((len(c) for c in classes), default=0)
    onehot = labels.new_zeros((b, t, k, *labels.shape[2:]), dtype=torch.float32)
    for i, cls in enumerate(classes):
        lab = labels[i]
        fg = torch.zeros_like(lab, dtype=torch.bool)
        for j, v in enumerate(cls):
            hit = lab == v
            onehot[i, :, j + 1] = hit.float()
            fg |= hit
        onehot[i, :, 0] = (~fg).float()
    pooled = F.adaptive_avg_pool2d(onehot.flatten(0, 1), grid)
    return pooled.unflatten(0, (b, t)).flatten(-2)


def match_slots(preds: list[torch.Tensor], targets: torch.Tensor, classes: list[list[int]],
                num_slots: int) -> list[np.ndarray]:
    """Hungarian matching per clip: for each foreground class, its slot. ``preds`` are
    (B, T, S, L) distributions over slots (summed costs when several)."""
    with torch.no_grad():
        cost = 0
        for p in preds:                                   # (B, S, K): -sum_t,l tgt_k log p_s
            cost = cost - torch.einsum("btkl,btsl->bsk", targets, p.clamp_min(EPS).log())
        cost = cost.cpu().numpy()
    out = []
    for i, cls in enumerate(classes):
        n = len(cls)
        if n + 1 > num_slots:
            raise ValueError(f"{n} objects in a clip need at least {n + 1} slots "
                             f"(one left for the background); the model has {num_slots}")
        if n == 0:
            out.append(np.zeros(0, dtype=int))
            continue
        rows, cols = linear_sum_assignment(cost[i][:, 1:n + 1].T)     # objects x slots
        assign = np.empty(n, dtype=int)
        assign[rows] = cols
        out.append(assign)
    return out


def fixed_slots(classes: list[list[int]], num_slots: int) -> list[np.ndarray]:
    """A fixed object-to-slot order: object label v -> slot v, the robot -> the last slot
    (slot 0 and the remaining ones are the background)."""
    out = []
    for cls in classes:
        assign = np.array([num_slots - 1 if v == ROBOT_LABEL else v for v in cls], dtype=int)
        if any(v != ROBOT_LABEL and not 0 < v < num_slots - 1 for v in cls):
            raise ValueError(f"a fixed slot order needs object labels below {num_slots - 1}, "
                             f"got {cls}")
        out.append(assign)
    return out


def centre_slots(centres: torch.Tensor, labels: torch.Tensor, classes: list[list[int]],
                 num_slots: int) -> list[np.ndarray]:
    """Hungarian matching per clip on the squared distance, summed over the frames where the
    object is visible, from each slot's decoder centre (B, T, S, 2) to each object's centroid;
    the last slot is kept for the robot (as in ``fixed_slots``), so the objects' slots compete
    only among slots 0..S-2."""
    cent, seen = object_centroids(labels, classes)
    with torch.no_grad():
        c = centres.detach()
        d = ((c[:, :, :, None] - cent[:, :, None]) ** 2).sum(-1)       # (B, T, S, K-1)
        cost = (d * seen[:, :, None].float()).sum(1).cpu().numpy()      # (B, S, K-1)
    out = []
    for i, cls in enumerate(classes):
        assign = np.empty(len(cls), dtype=int)
        objects = [j for j, v in enumerate(cls) if v != ROBOT_LABEL]
        if len(objects) + 2 > num_slots:
            raise ValueError(f"{len(objects)} objects and the robot need at least "
                             f"{len(objects) + 2} slots (one left for the background); the "
                             f"model has {num_slots}")
        assign[[j for j, v in enumerate(cls) if v == ROBOT_LABEL]] = num_slots - 1
        if objects:
            rows, cols = linear_sum_assignment(cost[i][: num_slots - 1, objects].T)
            assign[np.array(objects)[rows]] = cols
        out.append(assign)
    return out


ORDERS = ("matched", "label", "centre")


def grouped(pred: torch.Tensor, assign: list[np.ndarray], k: int) -> torch.Tensor:
    """(B, T, S, L) slot distributions -> (B, T, K, L): matched slots per object, the sum of
    the other slots as background."""
    b, t, s, l = pred.shape
    out = pred.new_zeros(b, t, k, l)
    for i, a in enumerate(assign):
        rest = torch.ones(s, dtype=torch.bool, device=pred.device)
        if len(a):
            idx = torch.as_tensor(a, device=pred.device)
            out[i, :, 1:1 + len(a)] = pred[i, :, idx]
            rest[idx] = False
        out[i, :, 0] = pred[i, :, rest].sum(1)
    return out


def kl_to_targets(targets: torch.Tensor, pred: torch.Tensor) -> torch.Tensor:
    """Mean over (B, T, L) of sum_k tgt_k (log tgt_k - log pred_k); 0 where tgt_k = 0."""
    t = targets
    term = torch.where(t > 0, t * (t.clamp_min(EPS).log() - pred.clamp_min(EPS).log()),
                       torch.zeros_like(t))
    return term.sum(2).mean()


def dice_to_targets(targets: torch.Tensor, pred: torch.Tensor) -> torch.Tensor:
    """Mean soft Dice loss over the foreground classes present in each clip (classes 1..K-1,
    sums over frames and locations): 0 when the masks equal the targets. Unlike the per-pixel
    KL it weighs a small object as much as a large one."""
    inter = (targets[:, :, 1:] * pred[:, :, 1:]).sum(dim=(1, 3))
    total = targets[:, :, 1:].sum(dim=(1, 3)) + pred[:, :, 1:].sum(dim=(1, 3))
    present = targets[:, :, 1:].sum(dim=(1, 3)) > 0
    if not present.any():
        return targets.new_zeros(())
    dice = 1 - 2 * inter / total.clamp_min(EPS)
    return dice[present].mean()


def object_centroids(labels: torch.Tensor, classes: list[list[int]]
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, T, K-1, 2) centroids (y, x in [0, 1], pixel centres) of each foreground class and
    (B, T, K-1) whether the class is visible in that frame."""
    b, t, h, w = labels.shape
    k = max((len(c) for c in classes), default=0)
    dev = labels.device
    ys = ((torch.arange(h, device=dev) + 0.5) / h).view(h, 1)
    xs = ((torch.arange(w, device=dev) + 0.5) / w).view(1, w)
    cent = torch.zeros(b, t, k, 2, device=dev)
    seen = torch.zeros(b, t, k, dtype=torch.bool, device=dev)
    for i, cls in enumerate(classes):
        for j, v in enumerate(cls):
            mk = (labels[i] == v).float()
            area = mk.sum((-1, -2))
            cent[i, :, j, 0] = (mk * ys).sum((-1, -2)) / area.clamp(min=1)
            cent[i, :, j, 1] = (mk * xs).sum((-1, -2)) / area.clamp(min=1)
            seen[i, :, j] = area > 0
    return cent, seen


def centre_loss(centres: torch.Tensor, labels: torch.Tensor, classes: list[list[int]],
                assign: list[np.ndarray]) -> torch.Tensor:
    """Squared distance between each matched slot's decoder centre (B, T, S, 2) and its
    object's centroid, over the frames where the object is visible."""
    cent, seen = object_centroids(labels, classes)
    errs = []
    for i, a in enumerate(assign):
        if len(a):
            idx = torch.as_tensor(a, device=centres.device)
            d = ((centres[i][:, idx] - cent[i, :, :len(a)]) ** 2).sum(-1)
            errs.append(d[seen[i, :, :len(a)]])
    errs = [e for e in errs if e.numel()]
    return torch.cat(errs).mean() if errs else centres.new_zeros(())


def mask_supervision_loss(masks: torch.Tensor, labels: torch.Tensor, grid: tuple[int, int],
                          attention: list[torch.Tensor] | torch.Tensor | None, num_slots: int,
                          order: str = "matched", centres: torch.Tensor | None = None,
                          centre_weight: float = 0.0) -> torch.Tensor:
    """``masks`` (B, T, S, L) decoder masks, ``labels`` (B, T, H, W) at the model's image size,
    ``attention`` (B, T, S, L) Slot Attention weights (or a list of them, e.g. one per
    iteration) or None; ``order`` is one of ``ORDERS``: "matched" (the Hungarian matching on the
    masks), "label" (``fixed_slots``) or "centre" (``centre_slots``, which needs ``centres``);
    ``centres`` (B, T, S, 2), a slot-relative decoder's centres, are pulled to their matched
    objects' centroids with ``centre_weight``."""
    classes = clip_classes(labels)
    targets = class_targets(labels, grid, classes)
    if attention is None:
        attention = []
    elif isinstance(attention, torch.Tensor):
        attention = [attention]
    preds = [masks, *attention]
    if order == "label":
        assign = fixed_slots(classes, num_slots)
    elif order == "centre":
        if centres is None:
            raise ValueError("order='centre' needs the slot centres of a relative decoder")
        assign = centre_slots(centres, labels, classes, num_slots)
    elif order == "matched":
        assign = match_slots(preds, targets, classes, num_slots)
    else:
        raise ValueError(f"unknown slot order {order!r}; valid: {', '.join(ORDERS)}")
    k = targets.shape[2]
    total = targets.new_zeros(())
    for p in preds:
        g = grouped(p, assign, k)
        total = total + kl_to_targets(targets, g) + dice_to_targets(targets, g)
    total = total / len(preds)
    if centres is not None and centre_weight > 0:
        total = total + centre_weight * centre_loss(centres, labels, classes, assign)
    return total
