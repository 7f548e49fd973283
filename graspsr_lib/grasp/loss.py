"""The detector's loss (thesis Section 2.2.3), with the gaps of the text filled the YOLO9000 way.

For a raw output and its :class:`~graspsr_lib.grasp.encoding.GridTargets` (slots with ``m^obj = 1``
answer for a ground truth ``g``), per image::

    L = lambda_coord * sum_m [(x^g - x)^2 + (y^g - y)^2]
      + lambda_coord * sum_m [(w^g - w)^2 + (h^g - h)^2]
      + lambda_prob  * sum_m (z^g - z)^2
      + lambda_class * sum_m CrossEntropy(theta^g, theta)
      + noobj_weight * sum_{no m, not ignored} z^2

``x, y, w, h`` are the decoded values in cell units (:func:`~graspsr_lib.grasp.encoding.decode_boxes`),
``z = sigmoid(t_z)``, the cross-entropy is over the angle-class logits (natural log), and
``z^g = |P n G| / |P u G|`` (Eq. II.1) is the exact Jaccard index of the decoded rectangle ``P`` (at
the angle of its most probable class, sizes clamped at 0) and the ground truth ``G``, recomputed every
step and held constant (no gradient), as in YOLO9000. The batch loss is the mean over images of ``L``.

Gaps of the thesis's text, each a :class:`LossConfig` field (``LossConfig.thesis_literal()`` gives the
literal reading):

* (a) nothing trains the probability of slots without a ground truth (literal: ``noobj_weight = 0``).
  YOLO9000 (``yolo-voc.cfg``: ``object_scale = 5``, the thesis's ``lambda_prob``, and
  ``noobject_scale = 1``) pushes their ``z`` towards 0 with weight 1, except for slots whose decoded
  rectangle already overlaps a ground truth of the image with Jaccard above ``thresh = 0.6``
  (``noobj_ignore_jaccard``; ``None`` penalises every empty slot);
* (b) which anchor of a cell answers for a ground truth: YOLO9000's anchor of best shape IoU
  (``assignment="best_anchor"``) or, literally, every anchor of the cell (``assignment="cell"``);
* (c) several ground truths in one cell: each claims its own slots as in (b); a slot claimed by
  several answers for the one whose shape fits its anchor best (without the offset: the one centred
  nearest the cell centre), and a ground truth left without any slot is counted in
  ``GridTargets.n_unassigned`` (see :func:`~graspsr_lib.grasp.encoding.encode_targets`).

YOLO9000's early-training pull of predictions towards the anchors is not used (the thesis does not
mention it).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from graspsr_lib.grasp.encoding import (
    ASSIGNMENTS,
    Assignment,
    GridTargets,
    angle_logits,
    check_raw,
    class_to_angle,
    decode_boxes,
    grasp_probability,
)
from graspsr_lib.grasp.jaccard_torch import jaccard_grasps
from graspsr_lib.grasp.rectangles import grasp_to_corners, jaccard


@dataclass(frozen=True)
class LossConfig:
    """Weights and gap-filling choices of the loss; record ``as_dict()`` with every result.

    Defaults: the thesis's ``lambda_coord = 1``, ``lambda_prob = 5``, ``lambda_class = 1`` and
    YOLO9000's answers to the gaps (see the module docstring).
    """

    lambda_coord: float = 1.0
    lambda_prob: float = 5.0
    lambda_class: float = 1.0
    noobj_weight: float = 1.0
    noobj_ignore_jaccard: float | None = 0.6
    assignment: Assignment = "best_anchor"

    def __post_init__(self) -> None:
        for name in ("lambda_coord", "lambda_prob", "lambda_class", "noobj_weight"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"LossConfig.{name}: expected a finite weight >= 0, got {value!r}")
        ignore = self.noobj_ignore_jaccard
        if ignore is not None and not 0.0 <= ignore <= 1.0:
            raise ValueError(
                f"LossConfig.noobj_ignore_jaccard: expected a Jaccard index in [0, 1] or None, got {ignore}"
            )
        if self.assignment not in ASSIGNMENTS:
            raise ValueError(f"LossConfig.assignment: expected one of {ASSIGNMENTS}, got {self.assignment!r}")

    @classmethod
    def thesis_literal(cls) -> LossConfig:
        """The text of Section 2.2.3 read literally: no no-object term, every anchor of the cell answers."""
        return cls(noobj_weight=0.0, noobj_ignore_jaccard=None, assignment="cell")

    def as_dict(self) -> dict[str, Any]:
        """The fields as plain values."""
        return asdict(self)


class LossTerms(NamedTuple):
    """The batch loss and its parts.

    total: scalar tensor (with gradient), the weighted loss, mean over the images of the batch.
    xy, wh, probability, angle_class, no_object: the unweighted sums of each term, mean over the images.
    n_matched: slots with ``m^obj = 1``; n_ignored: empty slots spared by ``noobj_ignore_jaccard``.
    """

    total: torch.Tensor
    xy: float
    wh: float
    probability: float
    angle_class: float
    no_object: float
    n_matched: int
    n_ignored: int


def _predicted_theta(raw: torch.Tensor, n_classes: int) -> torch.Tensor:
    """Angle ``(N, A, S_h, S_w)`` of the most probable class of each slot."""
    return class_to_angle(angle_logits(raw).argmax(dim=-1).float(), n_classes)


def _rectangles(xy_wh: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Corners ``(M, 4, 2)`` of boxes ``(M, 4)`` ``x, y, w, h`` at angles ``theta`` ``(M,)``, sizes clamped at 0."""
    sizes = np.clip(xy_wh[:, 2:], 0.0, None)
    return grasp_to_corners(np.column_stack([xy_wh[:, 0], xy_wh[:, 1], theta, sizes]))


def _ignored_slots_host(
    boxes: np.ndarray, theta: np.ndarray, empty: np.ndarray, image_grasps: list[np.ndarray], threshold: float
) -> np.ndarray:
    """bool ``(N, A, S_h, S_w)``: empty slots whose decoded rectangle has Jaccard > ``threshold`` with a
    ground truth of their image. Only pairs that can pass (circumscribed circles meet, areas within the
    threshold's ratio) are measured, in one call."""
    n = len(boxes)
    flat_boxes, flat_theta, flat_empty = boxes.reshape(n, -1, 4), theta.reshape(n, -1), empty.reshape(n, -1)
    slot_rows, truth_rows = [], []
    for i, truths in enumerate(image_grasps):
        slots = np.flatnonzero(flat_empty[i])
        if len(truths) == 0 or len(slots) == 0:
            continue
        mine = flat_boxes[i, slots]
        sizes = np.clip(mine[:, 2:], 0.0, None)
        radius_pred, radius_truth = 0.5 * np.hypot(*sizes.T), 0.5 * np.hypot(truths[:, 3], truths[:, 4])
        area_pred, area_truth = sizes.prod(axis=1)[:, None], (truths[:, 3] * truths[:, 4])[None, :]
        distance = np.hypot(mine[:, None, 0] - truths[None, :, 0], mine[:, None, 1] - truths[None, :, 1])
        # Jaccard <= min(area) / max(area), and 0 unless the circumscribed circles meet.
        possible = (distance < radius_pred[:, None] + radius_truth) & (
            np.minimum(area_pred, area_truth) > threshold * np.maximum(area_pred, area_truth)
        )
        slot_index, truth_index = np.nonzero(possible)
        slot_rows.append(i * flat_empty.shape[1] + slots[slot_index])
        truth_rows.append(truths[truth_index])
    ignored = np.zeros(empty.size, dtype=bool)
    if slot_rows:
        slot_flat, truths_flat = np.concatenate(slot_rows), np.concatenate(truth_rows)
        scores = jaccard(
            _rectangles(flat_boxes.reshape(-1, 4)[slot_flat], flat_theta.reshape(-1)[slot_flat]),
            grasp_to_corners(truths_flat),
        )
        ignored[slot_flat[scores > threshold]] = True
    return ignored.reshape(empty.shape)


def _padded_truths(image_grasps: list[np.ndarray], device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """The ground truths of every image, ``(N, G, 5)`` float64 ``[x, y, theta, w, h]`` in cell units padded to
    the most per image ``G``, and ``(N, G)`` bool, which are real."""
    n, g = len(image_grasps), max((len(t) for t in image_grasps), default=0)
    truths = np.zeros((n, g, 5))
    valid = np.zeros((n, g), dtype=bool)
    for i, t in enumerate(image_grasps):
        truths[i, : len(t)] = t
        valid[i, : len(t)] = True
    return torch.as_tensor(truths, device=device), torch.as_tensor(valid, device=device)


def _ignored_slots_device(predicted: torch.Tensor, empty: torch.Tensor, image_grasps: list[np.ndarray],
                   threshold: float) -> torch.Tensor:
    """bool ``(N, A, S_h, S_w)``: empty slots whose decoded rectangle (``predicted`` ``(N, A, S_h, S_w, 5)``
    ``[x, y, theta, w, h]`` float64, cell units) has Jaccard > ``threshold`` with a ground truth of their image.
    Only pairs that can pass (circumscribed circles meet, areas within the threshold's ratio) are measured,
    all of the batch in one call, on the device."""
    n = predicted.shape[0]
    flat, flat_empty = predicted.reshape(n, -1, 5), empty.reshape(n, -1)
    truths, valid = _padded_truths(image_grasps, predicted.device)
    ignored = torch.zeros_like(flat_empty)
    if truths.shape[1] == 0:
        return ignored.reshape(empty.shape)
    sizes = flat[..., 3:].clamp(min=0.0)
    radius_pred, radius_truth = 0.5 * torch.hypot(sizes[..., 0], sizes[..., 1]), 0.5 * torch.hypot(truths[..., 3], truths[..., 4])
    area_pred, area_truth = (sizes[..., 0] * sizes[..., 1])[:, :, None], (truths[..., 3] * truths[..., 4])[:, None, :]
    distance = torch.hypot(flat[:, :, None, 0] - truths[:, None, :, 0], flat[:, :, None, 1] - truths[:, None, :, 1])
    # Jaccard <= min(area) / max(area), and 0 unless the circumscribed circles meet.
    possible = ((distance < radius_pred[:, :, None] + radius_truth[:, None, :])
                & (torch.minimum(area_pred, area_truth) > threshold * torch.maximum(area_pred, area_truth))
                & valid[:, None, :] & flat_empty[:, :, None])
    image, slot, truth = torch.nonzero(possible, as_tuple=True)
    if image.numel():
        scores = jaccard_grasps(flat[image, slot], truths[image, truth])
        passed = scores > threshold
        ignored[image[passed], slot[passed]] = True
    return ignored.reshape(empty.shape)


def probability_targets(raw: torch.Tensor, boxes: torch.Tensor, targets: GridTargets, config: LossConfig, *,
                        on_device: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """The probability target ``z^g`` ``(M,)`` of every matched slot (the Jaccard index of its decoded rectangle,
    at its most probable angle class, with its ground truth) and the bool ``(N, A, S_h, S_w)`` empty slots
    spared by the ignore rule, without gradient.

    ``on_device``: computed as tensor code where the tensors are (:mod:`graspsr_lib.grasp.jaccard_torch`, the
    whole batch at once; what a GPU needs), else on the host with numpy (the metric's ``jaccard``; on a CPU
    this is several times faster than the tensor code, whose many small float64 operations cost more than
    the work). Both give the same values (``tests/grasp/test_loss_tensor.py``).
    """
    n_classes = targets.n_angle_classes
    mask = targets.mask
    theta = _predicted_theta(raw, n_classes)
    use_ignore = config.noobj_weight > 0 and config.noobj_ignore_jaccard is not None
    if on_device:
        predicted = torch.cat([boxes[..., :2], theta[..., None], boxes[..., 2:]], dim=-1).double()
        truth = torch.cat([targets.boxes[..., :2], targets.theta[..., None], targets.boxes[..., 2:]], dim=-1)
        z_target = jaccard_grasps(predicted[mask], truth[mask].double()).to(torch.float32)
        ignored = (_ignored_slots_device(predicted, ~mask, targets.image_grasps, config.noobj_ignore_jaccard)
                   if use_ignore else torch.zeros_like(mask))
        return z_target, ignored
    boxes_np = boxes.detach().cpu().numpy().astype(np.float64)
    theta_np = theta.cpu().numpy().astype(np.float64)
    mask_np = mask.cpu().numpy()
    truths = np.column_stack([targets.boxes[mask].cpu().numpy().astype(np.float64), targets.theta[mask].cpu().numpy()])
    z_np = (jaccard(_rectangles(boxes_np[mask_np], theta_np[mask_np]), grasp_to_corners(truths[:, [0, 1, 4, 2, 3]]))
            if len(truths) else np.zeros(0))
    ignored_np = (_ignored_slots_host(boxes_np, theta_np, ~mask_np, targets.image_grasps, config.noobj_ignore_jaccard)
                  if use_ignore else np.zeros_like(mask_np))
    return (torch.as_tensor(z_np, dtype=torch.float32, device=raw.device),
            torch.as_tensor(ignored_np, device=raw.device))


def grasp_loss(raw: torch.Tensor, targets: GridTargets, config: LossConfig = LossConfig()) -> LossTerms:
    """Loss of Section 2.2.3 for ``raw`` ``(N, A, 5 + C, S_h, S_w)`` against ``targets`` of the same grid.

    The targets carry the reparametrisation (offset, anchors) and must have been encoded with
    ``config.assignment`` (``ValueError`` otherwise, so that the recorded choice is the one used).
    """
    _, n_classes = check_raw(raw, targets.offset, targets.anchors)
    expected = tuple(targets.mask.shape)
    got = (raw.shape[0], raw.shape[1], raw.shape[3], raw.shape[4])
    if got != expected or n_classes != targets.n_angle_classes:
        raise ValueError(
            f"raw: expected (N, A, 5 + C, S_h, S_w) = ({expected[0]}, {expected[1]}, "
            f"{5 + targets.n_angle_classes}, {expected[2]}, {expected[3]}) to match the targets, got {tuple(raw.shape)}"
        )
    if targets.assignment != config.assignment:
        raise ValueError(
            f"targets were encoded with assignment={targets.assignment!r} but config.assignment="
            f"{config.assignment!r}; encode them with the config's assignment"
        )
    targets = targets.to(raw.device)
    n = raw.shape[0]
    boxes = decode_boxes(raw, offset=targets.offset, anchors=targets.anchors)
    z = grasp_probability(raw)
    mask = targets.mask

    matched_boxes = boxes[mask]
    truth_boxes = targets.boxes[mask]
    xy = ((matched_boxes[:, :2] - truth_boxes[:, :2]) ** 2).sum()
    wh = ((matched_boxes[:, 2:] - truth_boxes[:, 2:]) ** 2).sum()
    angle_class = F.cross_entropy(angle_logits(raw)[mask].float(), targets.angle_class[mask], reduction="sum")

    with torch.no_grad():
        z_target, ignored = probability_targets(raw, boxes, targets, config, on_device=raw.device.type != "cpu")
        no_object_mask = ~mask & ~ignored
    probability = ((z_target - z[mask]) ** 2).sum()
    no_object = (z[no_object_mask] ** 2).sum()
    total = (
        config.lambda_coord * (xy + wh)
        + config.lambda_prob * probability
        + config.lambda_class * angle_class
        + config.noobj_weight * no_object
    ) / n
    return LossTerms(
        total=total,
        xy=xy.item() / n,
        wh=wh.item() / n,
        probability=probability.item() / n,
        angle_class=angle_class.item() / n,
        no_object=no_object.item() / n,
        n_matched=int(mask.sum()),
        n_ignored=int(ignored.sum()),
    )
