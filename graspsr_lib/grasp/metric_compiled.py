"""The rectangle metric (thesis Section 2.3.1) on the compiled kernel, issue 16 item 5.

:func:`rectangle_metric_compiled` has the signature, the semantics and the booleans of
:func:`graspsr_lib.grasp.metric.rectangle_metric`: angle difference (mod pi) strictly below
``angle_threshold_deg`` AND Jaccard index strictly above ``jaccard_threshold`` for ANY ground truth of the
image. All pairs go through one compiled loop (:func:`graspsr_lib.grasp.overlap_kernel.metric_pairs`) over
the predictions and the concatenated ground truths with per-image offsets; the few pairs it flags are
decided again exactly as the numpy code decides them: an angle difference within
:data:`~graspsr_lib.grasp.overlap_kernel.ANGLE_MARGIN` of the threshold with numpy's own angle functions,
and a pair that is touching, collinear or near-degenerate (unsettled) or whose index lies within
:data:`graspsr_lib.grasp.metric.BORDERLINE` of a judged threshold on the careful path
(:func:`~graspsr_lib.grasp.rectangles.jaccard_careful`).

The per-image list of ground truths is read in one pass when every entry is a C-contiguous float64 array of
corners ``(M_i, 4, 2)`` (the form of the Cornell loaders); any other form (grasps ``(M_i, 5)``, integers,
lists) takes the numpy code's conversion, with its error messages.
"""
from __future__ import annotations

import operator
from collections.abc import Sequence

import numpy as np

from graspsr_lib.grasp.metric import (
    BORDERLINE,
    STANDARD_ANGLE_THRESHOLD_DEG,
    STANDARD_JACCARD_THRESHOLD,
    THESIS_JACCARD_THRESHOLDS,
    _check_thresholds,  # the numpy metric's own checks and stacking: same messages, same accepted forms
    _stack_uniform,
    as_rectangle_corners,
)
from graspsr_lib.grasp.overlap_kernel import ANGLE_BORDERLINE, metric_pairs, non_convex
from graspsr_lib.grasp.rectangles import jaccard_careful, opening_angle, opening_angle_difference

_SHAPE = operator.attrgetter("shape")
_DTYPE = operator.attrgetter("dtype")
_FLOAT64 = np.dtype(np.float64)
_ONE_RECTANGLE = (1, 4, 2)


def _stack_corner_arrays(ground_truths: Sequence[np.ndarray], n: int) -> tuple[np.ndarray, np.ndarray] | None:
    """All ground truths as corners ``(M, 4, 2)`` and offsets ``(n + 1,)`` in one pass when every entry is a
    C-contiguous float64 ndarray ``(M_i, 4, 2)`` with ``M_i >= 1`` and finite values, else ``None``."""
    if list(map(type, ground_truths)).count(np.ndarray) != n:
        return None
    if list(map(_DTYPE, ground_truths)).count(_FLOAT64) != n:
        return None
    shapes = list(map(_SHAPE, ground_truths))
    one_each = shapes.count(_ONE_RECTANGLE) == n  # the common case, checked without building a set
    if not one_each and not all(len(shape) == 3 and shape[0] >= 1 and shape[1:] == (4, 2) for shape in set(shapes)):
        return None
    try:
        data = b"".join(ground_truths)  # TypeError or BufferError for an array that is not C-contiguous
    except (TypeError, BufferError):
        return None
    stacked = np.frombuffer(data, dtype=np.float64).reshape(-1, 4, 2)
    if not np.isfinite(stacked).all():
        return None
    if one_each:
        return stacked, np.arange(n + 1, dtype=np.int64)
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.fromiter(map(len, ground_truths), dtype=np.int64, count=n), out=offsets[1:])
    return stacked, offsets


def _stack_any(ground_truths: Sequence[np.ndarray], n: int) -> tuple[np.ndarray, np.ndarray]:
    """Corners ``(M, 4, 2)`` and offsets ``(n + 1,)`` of ground truths in any form the numpy code takes
    (corners or grasps, any real dtype, nested lists), with its error messages."""
    counts = np.array(list(map(len, ground_truths)), dtype=np.int64).reshape(n)
    empty = np.flatnonzero(counts == 0)
    if empty.size:
        raise ValueError(
            f"ground_truths[{empty[0]}]: image {empty[0]} has no positive rectangle, so it cannot be scored; "
            f"drop unscorable images before calling and report how many were dropped ({empty.size} here)"
        )
    stacked = _stack_uniform(ground_truths)
    if stacked is None:  # mixed forms or bad input: convert one by one, naming the offending image
        per_image = [as_rectangle_corners(truth, f"ground_truths[{i}]") for i, truth in enumerate(ground_truths)]
        stacked = np.concatenate(per_image) if per_image else np.zeros((0, 4, 2))
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    return stacked, offsets


def pair_up(predictions: np.ndarray, ground_truths: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Prediction corners ``(N, 4, 2)``, all ground truths ``(M, 4, 2)`` (C-contiguous float64 px) and the
    offsets ``(N + 1,)`` of each image's ground truths; ``ValueError`` naming the offending argument."""
    predicted = np.ascontiguousarray(as_rectangle_corners(predictions, "predictions"))
    n = predicted.shape[0]
    if len(ground_truths) != n:
        raise ValueError(
            f"ground_truths: expected one array of positive rectangles per prediction ({n}), got {len(ground_truths)}"
        )
    stacked = _stack_corner_arrays(ground_truths, n) if n else None
    truths, offsets = stacked if stacked is not None else _stack_any(ground_truths, n)
    return predicted, np.ascontiguousarray(truths), offsets


def _redecide(predicted: np.ndarray, truths: np.ndarray, offsets: np.ndarray, pairs: np.ndarray,
              flags: np.ndarray, angle_threshold_rad: float) -> np.ndarray:
    """Scores ``(len(pairs),)`` of the flagged ``pairs`` (indices into ``truths``) as the numpy code gives
    them: the angle test with numpy's functions where it was borderline, the careful Jaccard index where
    the angles are close; a non-convex quad raises ``ValueError`` naming the image."""
    owner = np.searchsorted(offsets, pairs, side="right") - 1
    close = np.ones(pairs.shape[0], dtype=bool)
    recheck = (flags & ANGLE_BORDERLINE) != 0
    if recheck.any():
        close[recheck] = opening_angle_difference(opening_angle(predicted[owner[recheck]]),
                                                  opening_angle(truths[pairs[recheck]])) < angle_threshold_rad
    scores = np.zeros(pairs.shape[0])
    if close.any():
        first, second = predicted[owner[close]], truths[pairs[close]]
        for quads, label in ((first, "predictions[{image}]"),
                             (second, "ground_truths[{image}][{rectangle}]")):
            bad = non_convex(quads)
            if bad.any():
                at = int(np.argmax(bad))
                image, pair = int(owner[close][at]), int(pairs[close][at])
                name = label.format(image=image, rectangle=pair - int(offsets[image]))
                raise ValueError(f"{name}: the quad is not convex: {quads[at].tolist()}; expected the 4 corners "
                                 "in order round the rectangle (either direction)")
        scores[close] = jaccard_careful(first, second)
    return scores


def best_jaccard_for_thresholds(predictions: np.ndarray, ground_truths: Sequence[np.ndarray], angle_threshold_deg: float,
                                thresholds: Sequence[float]) -> np.ndarray:
    """Per image ``(N,)`` the best Jaccard index among the ground truths within the angle threshold (0 when
    none), pairs within :data:`BORDERLINE` of one of ``thresholds`` on the careful path."""
    return _best_jaccard_flat(*pair_up(predictions, ground_truths), angle_threshold_deg, thresholds)


def flat_offsets(offsets: np.ndarray, n: int, m: int) -> np.ndarray:
    """``offsets`` as int64 ``(n + 1,)`` from 0 to ``m``, every image with at least one ground truth;
    ``ValueError`` naming ``offsets`` otherwise."""
    array = np.asarray(offsets)
    if array.shape != (n + 1,) or not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"offsets: expected integers (N + 1,) = ({n + 1},), got {array.dtype} {array.shape}")
    if array[0] != 0 or array[-1] != m:
        raise ValueError(f"offsets: expected to start at 0 and end at the number of ground truths {m}, "
                         f"got {array[0]} ... {array[-1]}")
    empty = np.flatnonzero(np.diff(array) <= 0)
    if empty.size:
        raise ValueError(f"offsets: image {empty[0]} has no positive rectangle (offsets must increase strictly; "
                         f"{empty.size} such images)")
    return np.ascontiguousarray(array, dtype=np.int64)


def rectangle_metric_flat(
    predictions: np.ndarray,
    truths: np.ndarray,
    offsets: np.ndarray,
    *,
    jaccard_threshold: float = STANDARD_JACCARD_THRESHOLD,
    angle_threshold_deg: float = STANDARD_ANGLE_THRESHOLD_DEG,
) -> np.ndarray:
    """:func:`rectangle_metric_compiled` on a flat input: no per-image Python objects to read.

    Args:
        predictions: corners ``(N, 4, 2)`` px (or grasps ``(N, 5)``), one per image.
        truths: every image's positive rectangles concatenated, corners ``(M, 4, 2)`` px (or grasps ``(M, 5)``).
        offsets: ``(N + 1,)`` integers: image ``i``'s ground truths are ``truths[offsets[i]:offsets[i + 1]]``
            (strictly increasing from 0 to ``M``: every image has one).

    Returns:
        ``(N,)`` bool, the booleans of :func:`graspsr_lib.grasp.metric.rectangle_metric` on the same images.
    """
    _check_thresholds(jaccard_threshold, angle_threshold_deg)
    predicted = np.ascontiguousarray(as_rectangle_corners(predictions, "predictions"))
    stacked = np.ascontiguousarray(as_rectangle_corners(truths, "truths"))
    checked = flat_offsets(offsets, predicted.shape[0], stacked.shape[0])
    best = _best_jaccard_flat(predicted, stacked, checked, angle_threshold_deg, (jaccard_threshold,))
    return best > jaccard_threshold


def _best_jaccard_flat(predicted: np.ndarray, truths: np.ndarray, offsets: np.ndarray, angle_threshold_deg: float,
                       thresholds: Sequence[float]) -> np.ndarray:
    """:func:`best_jaccard_for_thresholds` of checked C-contiguous float64 corners ``(N, 4, 2)``, ``(M, 4, 2)`` and
    offsets ``(N + 1,)``."""
    n = predicted.shape[0]
    if n == 0:
        return np.zeros(0)
    angle_threshold_rad = float(np.deg2rad(angle_threshold_deg))
    scores = np.empty(truths.shape[0])
    flags = np.empty(truths.shape[0], dtype=np.uint8)
    if metric_pairs(predicted, truths, offsets, angle_threshold_rad, np.asarray(thresholds, dtype=np.float64),
                    BORDERLINE, scores, flags):
        pairs = np.flatnonzero(flags)
        scores[pairs] = _redecide(predicted, truths, offsets, pairs, flags[pairs], angle_threshold_rad)
    if truths.shape[0] == n:  # one ground truth per image
        return scores
    return np.maximum.reduceat(scores, offsets[:-1])


def best_jaccard_within_angle_compiled(
    predictions: np.ndarray,
    ground_truths: Sequence[np.ndarray],
    *,
    angle_threshold_deg: float = STANDARD_ANGLE_THRESHOLD_DEG,
) -> np.ndarray:
    """:func:`graspsr_lib.grasp.metric.best_jaccard_within_angle` on the compiled kernel: ``(N,)`` float, the
    best Jaccard index per image among the ground truths within the angle threshold, 0 where none is."""
    _check_thresholds(None, angle_threshold_deg)
    return best_jaccard_for_thresholds(predictions, ground_truths, angle_threshold_deg, ())


def rectangle_metric_compiled(
    predictions: np.ndarray,
    ground_truths: Sequence[np.ndarray],
    *,
    jaccard_threshold: float = STANDARD_JACCARD_THRESHOLD,
    angle_threshold_deg: float = STANDARD_ANGLE_THRESHOLD_DEG,
) -> np.ndarray:
    """Whether each image's top-1 prediction is a correct grasp: :func:`graspsr_lib.grasp.metric.rectangle_metric`
    on the compiled kernel, the same booleans.

    Args:
        predictions: one rectangle per image, corners ``(N, 4, 2)`` in pixels (or grasps ``(N, 5)``).
        ground_truths: ``N`` arrays, the positive rectangles of each image, ``(M_i, 4, 2)`` (or
            ``(M_i, 5)``); an image without positives raises ``ValueError``.
        jaccard_threshold: Jaccard index the match must exceed (strictly), in ``[0, 1)``.
        angle_threshold_deg: angle difference (mod pi) the match must stay strictly below, in degrees.

    Returns:
        ``(N,)`` bool: correct iff ANY ground truth has angle difference ``< angle_threshold_deg`` AND
        Jaccard index ``> jaccard_threshold``.
    """
    _check_thresholds(jaccard_threshold, angle_threshold_deg)
    best = best_jaccard_for_thresholds(predictions, ground_truths, angle_threshold_deg, (jaccard_threshold,))
    return best > jaccard_threshold


def rectangle_metric_at_thresholds_compiled(
    predictions: np.ndarray,
    ground_truths: Sequence[np.ndarray],
    *,
    jaccard_thresholds: Sequence[float] = THESIS_JACCARD_THRESHOLDS,
    angle_threshold_deg: float = STANDARD_ANGLE_THRESHOLD_DEG,
) -> dict[float, np.ndarray]:
    """:func:`graspsr_lib.grasp.metric.rectangle_metric_at_thresholds` on the compiled kernel: threshold ->
    ``(N,)`` bool from one pass."""
    for threshold in jaccard_thresholds:
        _check_thresholds(threshold, angle_threshold_deg)
    best = best_jaccard_for_thresholds(predictions, ground_truths, angle_threshold_deg, tuple(jaccard_thresholds))
    return {float(threshold): best > threshold for threshold in jaccard_thresholds}
