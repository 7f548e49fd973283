"""The detector's grid, anchors and reparametrisation of the 5D grasp (thesis Section 2.2.2).

Grid. The network's output has one cell per stride (32 input pixels for all three backbones); cell
``(c_x, c_y)`` (column, row) covers input pixels ``[c_x * stride, (c_x + 1) * stride)`` x
``[c_y * stride, (c_y + 1) * stride)``. Grid coordinates ("cell units") are input pixels divided by the
stride, so each cell is 1 x 1 as the thesis normalises. The backbones use ceil arithmetic (padded
pools and strided convolutions), so an ``H x W`` input gives ``S_h x S_w = ceil(H / 32) x ceil(W / 32)``
cells: 7 x 7 at 224 and 12 x 12 at 360 for AlexNet, Darknet-19 and ResNet-50 alike (see
:func:`grid_shape`). At 360 the grid covers 384 pixels: the last row and column of cells reach 24
pixels into the padding, and every pixel of the image lies in exactly one cell.

Raw network output ``raw`` ``(N, A, 5 + C, S_h, S_w)``: per anchor ``a`` and cell, the channels
``[t_x, t_y, t_w, t_h, t_z, l_0, ..., l_{C-1}]`` with ``l_k`` the logit of angle class ``k``.

Offset (the thesis's reparametrisation, ``offset=True``), in cell units:
``x = sigmoid(t_x) + c_x``, ``y = sigmoid(t_y) + c_y``, ``w = p_w exp(t_w)``, ``h = p_h exp(t_h)``,
with the anchor ``(p_w, p_h)`` (``w``: gripper opening, ``h``: plate length; :data:`THESIS_ANCHORS`).

No offset (``offset=False``, the "-" rows of Table 2.1, MultiGrasp-style direct regression): one
predictor per cell (``A = 1``, no anchors), ``x = c_x + t_x``, ``y = c_y + t_y``, ``w = t_w``,
``h = t_h`` in cell units. The grid, the angle classes and the probability target are unchanged.

Both: grasp probability ``z = sigmoid(t_z)`` (trained towards the Jaccard index of the decoded and the
ground-truth rectangle, thesis Eq. II.1), and the angle as a classification over the thesis's
``{0, pi/18, ..., pi}``. Angles 0 and pi are the same parallel-jaw grasp, so there are
``C = 18`` distinct classes: class ``k`` is ``theta_k = k pi / 18``, ``k = 0..17``, and a grasp angle
``theta`` in ``[0, pi)`` takes the nearest class modulo pi (:func:`angle_to_class`): angles within
5 degrees below pi belong to class 0, like those within 5 degrees above 0.

Flattened predictions (:func:`decode`) are ordered ``index = (a * S_h + c_y) * S_w + c_x``.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
import torch

from graspsr_lib.grasp.rectangles import corners_to_grasp, wrap_angle

STRIDE_PX = 32
"""Input pixels per grid cell of every backbone (five halvings)."""
N_ANGLE_CLASSES = 18
"""The thesis's angle classes {0, pi/18, ..., pi} with 0 and pi merged (Section 2.2.3)."""
BOX_CHANNELS = 5
"""Channels per anchor before the angle logits: ``t_x, t_y, t_w, t_h, t_z``."""

THESIS_ANCHORS: np.ndarray = np.array(
    [(0.76, 1.99), (0.76, 3.20), (1.99, 0.76), (1.99, 1.99), (1.99, 3.20), (3.20, 3.20), (3.20, 0.76)]
)
"""The 7 anchor boxes ``(p_w, p_h)`` in cell units, ``(7, 2)``, as printed in thesis Section 2.2.2 (read-only)."""
THESIS_ANCHORS.setflags(write=False)
THESIS_ANCHORS_SOURCE = (
    "thesis Section 2.2.2: (p_w, p_h) in {(0.76, 1.99), (0.76, 3.20), (1.99, 0.76), (1.99, 1.99), "
    "(1.99, 3.20), (3.20, 3.20), (3.20, 0.76)}, cell units (1 cell = 32 input pixels), w = gripper opening, "
    "h = plate length"
)

Assignment = Literal["best_anchor", "cell"]
ASSIGNMENTS: tuple[str, ...] = ("best_anchor", "cell")


def grid_shape(height: int, width: int, stride: int = STRIDE_PX) -> tuple[int, int]:
    """``(S_h, S_w) = (ceil(height / stride), ceil(width / stride))``, the backbones' output size.

    224 -> 7, 360 -> 12, 320 x 416 -> 10 x 13. Raises ``ValueError`` for an input smaller than the stride.
    """
    if height < stride or width < stride:
        raise ValueError(
            f"image of {height}x{width} pixels is smaller than the network stride: expected at least "
            f"{stride}x{stride}"
        )
    return math.ceil(height / stride), math.ceil(width / stride)


def angle_to_class(theta: np.ndarray, n_classes: int = N_ANGLE_CLASSES) -> np.ndarray:
    """Angle class ``(...)`` int64 of grasp angles ``theta`` (radians, any value; used modulo pi).

    The nearest of ``k pi / n_classes``, ``k = 0..n_classes - 1``, modulo pi: 0 and pi (and pi - 1e-9)
    are class 0; with 18 classes, ``17 pi / 18`` is class 17.
    """
    _check_classes(n_classes)
    bins = np.rint(wrap_angle(theta) / (np.pi / n_classes)).astype(np.int64)
    return np.mod(bins, n_classes)


def class_to_angle(classes: np.ndarray | torch.Tensor, n_classes: int = N_ANGLE_CLASSES) -> np.ndarray | torch.Tensor:
    """Angle ``k pi / n_classes`` (radians, in ``[0, pi)``) of angle classes ``k`` (numpy or torch)."""
    _check_classes(n_classes)
    return classes * (np.pi / n_classes)


def _check_classes(n_classes: int) -> None:
    if not isinstance(n_classes, (int, np.integer)) or n_classes < 1:
        raise ValueError(f"n_angle_classes: expected a positive integer, got {n_classes!r}")


def check_anchors(offset: bool, anchors: np.ndarray | None) -> np.ndarray | None:
    """The anchors as float64 ``(A, 2)`` (``offset=True``) or ``None`` (``offset=False``); ``ValueError`` else."""
    if not offset:
        if anchors is not None:
            raise ValueError("anchors: offset=False regresses x, y, w, h directly and uses no anchors; pass None")
        return None
    if anchors is None:
        raise ValueError("anchors: offset=True needs anchor boxes (A, 2) (p_w, p_h) in cell units, got None")
    array = np.array(anchors, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2 or len(array) == 0:
        raise ValueError(f"anchors: expected shape (A, 2) (p_w, p_h) in cell units with A >= 1, got {array.shape}")
    if not (np.isfinite(array).all() and (array > 0).all()):
        raise ValueError(f"anchors: expected positive finite sizes in cell units, got {array.tolist()}")
    return array


def n_predictors(offset: bool, anchors: np.ndarray | None) -> int:
    """Predictors per cell ``A``: the number of anchors with the offset, 1 without."""
    checked = check_anchors(offset, anchors)
    return 1 if checked is None else len(checked)


def shape_iou(w: np.ndarray, h: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """Jaccard index ``(..., A)`` of a box ``w x h`` ``(...)`` and each anchor ``(A, 2)`` sharing its centre
    and orientation (YOLO9000's anchor matching: only the shapes matter)."""
    w, h = np.asarray(w, dtype=np.float64)[..., None], np.asarray(h, dtype=np.float64)[..., None]
    inter = np.minimum(w, anchors[:, 0]) * np.minimum(h, anchors[:, 1])
    union = w * h + anchors[:, 0] * anchors[:, 1] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


@dataclass
class GridTargets:
    """Training targets on the grid of a batch (thesis Section 2.2.3), channel-last per slot.

    A slot is one (anchor ``a``, cell ``(c_y, c_x)``) pair. Attributes:
        mask: bool ``(N, A, S_h, S_w)``, ``m^obj``: the slot answers for a ground truth.
        boxes: float32 ``(N, A, S_h, S_w, 4)``, that ground truth's ``x, y, w, h`` in cell units.
        theta: float32 ``(N, A, S_h, S_w)``, its angle in radians, ``[0, pi)``.
        angle_class: int64 ``(N, A, S_h, S_w)``, its angle class (0 where ``mask`` is False).
        image_grasps: per image, every ground truth that lies on the grid, ``(M_i, 5)``
            ``[x, y, theta, w, h]`` in cell units (used by the loss's no-object ignore rule).
        stride, offset, anchors, n_angle_classes, assignment: the encoding that produced them.
        n_ground_truths: ground truths given; n_outside: of them, centred off the grid (ignored);
        n_unassigned: of those on the grid, left without a slot by the collision rule.
    """

    mask: torch.Tensor
    boxes: torch.Tensor
    theta: torch.Tensor
    angle_class: torch.Tensor
    image_grasps: list[np.ndarray]
    stride: float
    offset: bool
    anchors: np.ndarray | None
    n_angle_classes: int
    n_ground_truths: int = 0
    n_outside: int = 0
    n_unassigned: int = 0
    assignment: str = "best_anchor"

    def to(self, device: torch.device | str) -> GridTargets:
        """The same targets with the tensors on ``device``."""
        return GridTargets(
            mask=self.mask.to(device), boxes=self.boxes.to(device), theta=self.theta.to(device),
            angle_class=self.angle_class.to(device), image_grasps=self.image_grasps, stride=self.stride,
            offset=self.offset, anchors=self.anchors, n_angle_classes=self.n_angle_classes,
            n_ground_truths=self.n_ground_truths, n_outside=self.n_outside, n_unassigned=self.n_unassigned,
            assignment=self.assignment,
        )


def _as_image_grasps(rectangles: np.ndarray, index: int) -> np.ndarray:
    """Grasps ``(M, 5)`` of image ``index`` given as grasps ``(M, 5)`` or corners ``(M, 4, 2)``."""
    array = np.asarray(rectangles, dtype=np.float64)
    if array.size == 0:
        return np.zeros((0, 5))
    if array.ndim == 3 and array.shape[1:] == (4, 2):
        return corners_to_grasp(array)
    if array.ndim == 2 and array.shape[1] == 5:
        if not np.isfinite(array).all() or (array[:, 3:] < 0).any():
            raise ValueError(
                f"grasps_per_image[{index}]: expected finite [x, y, theta, w, h] with w, h >= 0 (input pixels)"
            )
        return array
    raise ValueError(
        f"grasps_per_image[{index}]: expected grasps (M, 5) [x, y, theta, w, h] or corners (M, 4, 2) in input "
        f"pixels, got shape {array.shape}"
    )


def encode_targets(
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

    Batched: every ground truth of the batch is placed at once (array code, no loop over ground truths);
    ``tests/grasp/test_encoding_batched.py`` checks it against the former per-ground-truth loop.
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
    per_image = [_as_image_grasps(rectangles, i) for i, rectangles in enumerate(grasps_per_image)]
    counts = np.array([len(g) for g in per_image], dtype=np.int64)
    n_total = int(counts.sum())
    # every ground truth of the batch at once, in image order and, within an image, in the order given
    cells = np.concatenate(per_image) if n_total else np.zeros((0, 5))
    image_of = np.repeat(np.arange(n, dtype=np.int64), counts)
    cells[:, [0, 1, 3, 4]] /= stride
    cells[:, 2] = wrap_angle(cells[:, 2])
    col, row = np.floor(cells[:, 0]).astype(np.int64), np.floor(cells[:, 1]).astype(np.int64)
    on_grid = (col >= 0) & (col < s_w) & (row >= 0) & (row < s_h)
    n_outside = int((~on_grid).sum())
    cells, col, row, image_of = cells[on_grid], col[on_grid], row[on_grid], image_of[on_grid]
    image_grasps = [cells[image_of == i] for i in range(n)]
    classes = angle_to_class(cells[:, 2], n_angle_classes)
    truth = np.arange(len(cells))
    # candidate (ground truth, anchor) pairs and the score by which a slot chooses among its candidates
    if checked is None:
        cand_truth, cand_anchor = truth, np.zeros(len(cells), dtype=np.int64)
        score = -np.hypot(cells[:, 0] - col - 0.5, cells[:, 1] - row - 0.5)
    else:
        ious = shape_iou(cells[:, 3], cells[:, 4], checked)  # (G, A)
        if assignment == "best_anchor":
            cand_truth, cand_anchor = truth, np.argmax(ious, axis=1) if len(cells) else np.zeros(0, np.int64)
            score = ious[truth, cand_anchor]
        else:
            cand_truth, cand_anchor = np.repeat(truth, a_count), np.tile(np.arange(a_count), len(cells))
            score = ious.reshape(-1)
    slot = ((image_of[cand_truth] * a_count + cand_anchor) * s_h + row[cand_truth]) * s_w + col[cand_truth]
    # each slot answers for its best-scoring candidate, the first listed on ties
    by_slot = np.lexsort((cand_truth, -score, slot))
    first = np.ones(len(by_slot), dtype=bool)
    first[1:] = slot[by_slot][1:] != slot[by_slot][:-1]
    winners = by_slot[first & (score[by_slot] > -np.inf)]
    won_slot, won_truth = slot[winners], cand_truth[winners]
    mask = np.zeros(n * a_count * s_h * s_w, dtype=bool)
    boxes = np.zeros((n * a_count * s_h * s_w, 4), dtype=np.float32)
    theta = np.zeros(n * a_count * s_h * s_w, dtype=np.float32)
    angle_class = np.zeros(n * a_count * s_h * s_w, dtype=np.int64)
    mask[won_slot] = True
    boxes[won_slot] = cells[won_truth][:, [0, 1, 3, 4]]
    theta[won_slot] = cells[won_truth, 2]
    angle_class[won_slot] = classes[won_truth]
    shape = (n, a_count, s_h, s_w)
    n_unassigned = len(cells) - len(np.unique(won_truth))
    return GridTargets(
        mask=torch.from_numpy(mask.reshape(shape)),
        boxes=torch.from_numpy(boxes.reshape(*shape, 4)),
        theta=torch.from_numpy(theta.reshape(shape)),
        angle_class=torch.from_numpy(angle_class.reshape(shape)),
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


def check_raw(raw: torch.Tensor, offset: bool, anchors: np.ndarray | None) -> tuple[int, int]:
    """``(A, C)`` of a raw output ``(N, A, 5 + C, S_h, S_w)``; ``ValueError`` naming the expected shape."""
    a_count = n_predictors(offset, anchors)
    if not isinstance(raw, torch.Tensor) or raw.ndim != 5 or raw.shape[1] != a_count or raw.shape[2] <= BOX_CHANNELS:
        shape = tuple(raw.shape) if isinstance(raw, torch.Tensor) else type(raw).__name__
        raise ValueError(
            f"raw: expected a tensor (N, A={a_count}, 5 + C, S_h, S_w) with C >= 1 angle classes, got {shape}"
        )
    return a_count, raw.shape[2] - BOX_CHANNELS


def cell_offsets(s_h: int, s_w: int, device: torch.device | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """``(c_x, c_y)``, each ``(S_h, S_w)`` float32: the top-left corner of each cell in cell units."""
    c_y, c_x = torch.meshgrid(
        torch.arange(s_h, dtype=torch.float32, device=device),
        torch.arange(s_w, dtype=torch.float32, device=device),
        indexing="ij",
    )
    return c_x, c_y


def decode_boxes(raw: torch.Tensor, *, offset: bool, anchors: np.ndarray | None) -> torch.Tensor:
    """``x, y, w, h`` in cell units, ``(N, A, S_h, S_w, 4)``, of a raw output (differentiable).

    Offset: ``x = sigmoid(t_x) + c_x``, ``w = p_w exp(t_w)``; no offset: ``x = c_x + t_x``, ``w = t_w``.
    """
    check_raw(raw, offset, anchors)
    s_h, s_w = raw.shape[-2:]
    c_x, c_y = cell_offsets(s_h, s_w, raw.device)
    t = raw[:, :, :4].float()
    if offset:
        prior = torch.tensor(np.asarray(anchors), dtype=torch.float32, device=raw.device)
        x = torch.sigmoid(t[:, :, 0]) + c_x
        y = torch.sigmoid(t[:, :, 1]) + c_y
        w = prior[None, :, 0, None, None] * torch.exp(t[:, :, 2])
        h = prior[None, :, 1, None, None] * torch.exp(t[:, :, 3])
    else:
        x, y, w, h = t[:, :, 0] + c_x, t[:, :, 1] + c_y, t[:, :, 2], t[:, :, 3]
    return torch.stack([x, y, w, h], dim=-1)


def angle_logits(raw: torch.Tensor) -> torch.Tensor:
    """Angle-class logits ``(N, A, S_h, S_w, C)`` of a raw output ``(N, A, 5 + C, S_h, S_w)``."""
    return raw[:, :, BOX_CHANNELS:].permute(0, 1, 3, 4, 2)


def grasp_probability(raw: torch.Tensor) -> torch.Tensor:
    """Grasp probability ``z = sigmoid(t_z)`` ``(N, A, S_h, S_w)``."""
    return torch.sigmoid(raw[:, :, 4].float())


class Decoded(NamedTuple):
    """Every prediction of a batch, flattened over slots (``M = A * S_h * S_w``).

    grasps: float32 ``(N, M, 5)`` ``[x, y, theta, w, h]`` in input pixels; ``theta`` is the angle of the
    most probable class, ``w, h`` clamped at 0 (direct regression can go negative).
    probability: ``(N, M)``, the grasp probability ``z``.
    angle_probabilities: ``(N, M, C)``, softmax over the angle classes.
    """

    grasps: torch.Tensor
    probability: torch.Tensor
    angle_probabilities: torch.Tensor


def decode(raw: torch.Tensor, *, stride: float, offset: bool, anchors: np.ndarray | None) -> Decoded:
    """Grasps in input pixels, their probabilities and angle-class probabilities from a raw output.

    Args:
        raw: ``(N, A, 5 + C, S_h, S_w)`` network output.
        stride: input pixels per cell.
        offset, anchors: the reparametrisation (see the module docstring).
    """
    _, n_classes = check_raw(raw, offset, anchors)
    n = raw.shape[0]
    boxes = decode_boxes(raw, offset=offset, anchors=anchors) * stride
    boxes[..., 2:] = boxes[..., 2:].clamp(min=0.0)
    angle_probabilities = torch.softmax(angle_logits(raw).float(), dim=-1)
    theta = class_to_angle(angle_probabilities.argmax(dim=-1).float(), n_classes)
    grasps = torch.stack([boxes[..., 0], boxes[..., 1], theta, boxes[..., 2], boxes[..., 3]], dim=-1)
    return Decoded(
        grasps=grasps.reshape(n, -1, 5),
        probability=grasp_probability(raw).reshape(n, -1),
        angle_probabilities=angle_probabilities.reshape(n, -1, n_classes),
    )
