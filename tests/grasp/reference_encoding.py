"""The per-ground-truth loop of ``encode_targets`` as it was before the batched version (commit 867e038), kept
as the reference the batched code must reproduce exactly (tests/grasp/test_encoding_batched.py)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from graspsr_lib.grasp.encoding import (
    ASSIGNMENTS,
    N_ANGLE_CLASSES,
    Assignment,
    GridTargets,
    _as_image_grasps,
    _check_classes,
    angle_to_class,
    check_anchors,
    shape_iou,
)
from graspsr_lib.grasp.rectangles import wrap_angle


def encode_targets_loop(
    grasps_per_image: Sequence[np.ndarray],
    grid_shape: tuple[int, int],
    stride: float,
    *,
    offset: bool,
    anchors: np.ndarray | None,
    assignment: Assignment = "best_anchor",
    n_angle_classes: int = N_ANGLE_CLASSES,
) -> GridTargets:
    """Assign the ground-truth grasps of each image to grid slots.

    Args:
        grasps_per_image: per image, its positive rectangles in input pixels, as grasps ``(M_i, 5)``
            ``[x, y, theta, w, h]`` or corners ``(M_i, 4, 2)``.
        grid_shape: ``(S_h, S_w)`` of the network output (``raw.shape[-2:]``).
        stride: input pixels per cell (:data:`STRIDE_PX`).
        offset, anchors: the reparametrisation (anchors ``(A, 2)`` in cell units with the offset, ``None``
            without).
        assignment: which slots answer for a ground truth centred in cell ``i`` (thesis: ``m_ij = 1`` if the
            ground truth is in the ``i``-th cell, leaving ``j`` open):

            * ``"best_anchor"`` (YOLO9000): only the anchor of best :func:`shape_iou` with the ground truth;
            * ``"cell"`` (thesis-literal): every anchor of the cell.

    Several ground truths claiming one slot (the rule for several in one cell): the slot answers for the
    one whose shape fits its anchor best (largest :func:`shape_iou`; first listed on ties). Without the
    offset (one predictor, no anchor) it answers for the one centred nearest the cell centre. So under
    ``"best_anchor"`` two ground truths in a cell keep separate slots unless they share a best anchor,
    and under ``"cell"`` the anchors of the cell are shared out by shape. Ground truths left without a
    slot are counted in ``n_unassigned``; those centred off the grid in ``n_outside``.
    """
    s_h, s_w = (int(v) for v in grid_shape)
    if s_h < 1 or s_w < 1:
        raise ValueError(f"grid_shape: expected (S_h, S_w) >= (1, 1), got {grid_shape}")
    if not stride > 0:
        raise ValueError(f"stride: expected input pixels per cell > 0, got {stride}")
    if assignment not in ASSIGNMENTS:
        raise ValueError(f"assignment: expected one of {ASSIGNMENTS}, got {assignment!r}")
    checked = check_anchors(offset, anchors)
    _check_classes(n_angle_classes)
    a_count = 1 if checked is None else len(checked)
    n = len(grasps_per_image)
    mask = np.zeros((n, a_count, s_h, s_w), dtype=bool)
    boxes = np.zeros((n, a_count, s_h, s_w, 4), dtype=np.float32)
    theta = np.zeros((n, a_count, s_h, s_w), dtype=np.float32)
    angle_class = np.zeros((n, a_count, s_h, s_w), dtype=np.int64)
    priority = np.full((n, a_count, s_h, s_w), -np.inf)
    owner = np.full((n, a_count, s_h, s_w), -1, dtype=np.int64)
    image_grasps: list[np.ndarray] = []
    n_total = n_outside = n_unassigned = 0
    for i, rectangles in enumerate(grasps_per_image):
        grasps = _as_image_grasps(rectangles, i)
        n_total += len(grasps)
        cells = grasps.copy()
        cells[:, [0, 1, 3, 4]] /= stride
        cells[:, 2] = wrap_angle(cells[:, 2])
        col, row = np.floor(cells[:, 0]).astype(np.int64), np.floor(cells[:, 1]).astype(np.int64)
        on_grid = (col >= 0) & (col < s_w) & (row >= 0) & (row < s_h)
        n_outside += int((~on_grid).sum())
        cells, col, row = cells[on_grid], col[on_grid], row[on_grid]
        image_grasps.append(cells)
        classes = angle_to_class(cells[:, 2], n_angle_classes)
        for g, (x, y, angle, w, h) in enumerate(cells):
            if checked is None:
                slots = np.array([0])
                scores = np.array([-np.hypot(x - col[g] - 0.5, y - row[g] - 0.5)])
            else:
                ious = shape_iou(w, h, checked)
                slots = np.array([int(np.argmax(ious))]) if assignment == "best_anchor" else np.arange(a_count)
                scores = ious[slots]
            for a, score in zip(slots, scores):
                if score > priority[i, a, row[g], col[g]]:
                    priority[i, a, row[g], col[g]] = score
                    owner[i, a, row[g], col[g]] = g
                    mask[i, a, row[g], col[g]] = True
                    boxes[i, a, row[g], col[g]] = (x, y, w, h)
                    theta[i, a, row[g], col[g]] = angle
                    angle_class[i, a, row[g], col[g]] = classes[g]
        n_unassigned += len(cells) - len(np.unique(owner[i][owner[i] >= 0]))
    return GridTargets(
        mask=torch.from_numpy(mask),
        boxes=torch.from_numpy(boxes),
        theta=torch.from_numpy(theta),
        angle_class=torch.from_numpy(angle_class),
        image_grasps=image_grasps,
        stride=float(stride),
        offset=offset,
        anchors=checked,
        n_angle_classes=n_angle_classes,
        n_ground_truths=n_total,
        n_outside=n_outside,
        n_unassigned=n_unassigned,
        assignment=assignment,
    )
