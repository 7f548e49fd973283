"""The rectangle metric of the Cornell grasp benchmark (thesis Section 2.3.1).

A predicted grasp rectangle is correct when, for ANY ground-truth positive rectangle of its image, the
opening angles differ (modulo pi) by less than ``angle_threshold_deg`` (30 degrees) AND their Jaccard
index (thesis Eq. II.1) exceeds ``jaccard_threshold`` (25% standard; the thesis also reports 30, 35 and
40%). Both inequalities are strict. The angle of a rectangle is that of its opening edge ``p0 -> p1``
(see :mod:`graspsr_lib.grasp.rectangles`); the Jaccard index is the exact polygon IoU.

Rectangles may be given as corners ``(K, 4, 2)`` (canonical, as in the Cornell files) or as grasp
vectors ``(K, 5)`` ``[x, y, theta, w, h]``, which are converted with
:func:`~graspsr_lib.grasp.rectangles.grasp_to_corners`.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from graspsr_lib.grasp.rectangles import (
    grasp_to_corners,
    jaccard,
    jaccard_careful,
    opening_angle,
    opening_angle_difference,
)

THESIS_JACCARD_THRESHOLDS: tuple[float, ...] = (0.25, 0.30, 0.35, 0.40)
"""Jaccard thresholds at which the thesis reports Cornell accuracy (Table 2.1: 25%, 30%, 35%, 40%)."""
STANDARD_JACCARD_THRESHOLD = 0.25
STANDARD_ANGLE_THRESHOLD_DEG = 30.0
BORDERLINE = 1e-9
"""A pair whose Jaccard index (fast path) lies within this of a threshold being judged is recomputed on
the careful path (:func:`~graspsr_lib.grasp.rectangles.jaccard_careful`), so an index that equals a
threshold up to rounding (integer boxes give exact fractions) is judged exactly as the earlier code did."""


def as_rectangle_corners(rectangles: np.ndarray, name: str) -> np.ndarray:
    """Corners ``(K, 4, 2)`` of ``rectangles`` given as corners ``(K, 4, 2)`` or grasps ``(K, 5)``.

    ``ValueError`` naming ``name`` for any other shape or a non-finite value.
    """
    array = np.asarray(rectangles, dtype=np.float64)
    if not np.isfinite(array).all():
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise ValueError(f"{name}: expected finite values, got {array[bad]} at index {bad}")
    if array.ndim == 3 and array.shape[1:] == (4, 2):
        return array
    if array.ndim == 2 and array.shape[1] == 5:
        return grasp_to_corners(array)
    raise ValueError(
        f"{name}: expected corners (K, 4, 2) or grasps (K, 5) [x, y, theta, w, h], got shape {array.shape}"
    )


def _check_thresholds(jaccard_threshold: float | None, angle_threshold_deg: float) -> None:
    if jaccard_threshold is not None and not 0.0 <= jaccard_threshold < 1.0:
        raise ValueError(f"jaccard_threshold: expected a fraction in [0, 1), got {jaccard_threshold}")
    if not 0.0 < angle_threshold_deg <= 90.0:
        raise ValueError(f"angle_threshold_deg: expected degrees in (0, 90], got {angle_threshold_deg}")


def _pair_up(
    predictions: np.ndarray, ground_truths: Sequence[np.ndarray]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Prediction corners ``(N, 4, 2)``, all ground truths stacked ``(M, 4, 2)``, owner image of each ``(M,)``."""
    predicted = as_rectangle_corners(predictions, "predictions")
    n = predicted.shape[0]
    if len(ground_truths) != n:
        raise ValueError(
            f"ground_truths: expected one array of positive rectangles per prediction ({n}), got {len(ground_truths)}"
        )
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
    owner = np.repeat(np.arange(n), counts)
    return predicted, stacked, owner


def _stack_uniform(ground_truths: Sequence[np.ndarray]) -> np.ndarray | None:
    """All ground truths as corners ``(M, 4, 2)`` in one step when they share a valid form, else ``None``."""
    if len(ground_truths) == 0:
        return np.zeros((0, 4, 2))
    try:
        # dtype given: numpy skips resolving a common type over every array (about half the time for
        # 200 k single-rectangle arrays); integers and other floats are cast as astype would
        stacked = np.concatenate(ground_truths, dtype=np.float64, casting="same_kind")
    except (ValueError, TypeError):
        return None
    if not np.isfinite(stacked).all():
        return None
    if stacked.ndim == 3 and stacked.shape[1:] == (4, 2):
        return stacked
    if stacked.ndim == 2 and stacked.shape[1] == 5:
        return as_rectangle_corners(stacked, "ground_truths")
    return None


def best_jaccard_within_angle(
    predictions: np.ndarray,
    ground_truths: Sequence[np.ndarray],
    *,
    angle_threshold_deg: float = STANDARD_ANGLE_THRESHOLD_DEG,
) -> np.ndarray:
    """Per image, the largest Jaccard index among the ground truths within the angle threshold.

    Args:
        predictions: top-1 prediction per image, corners ``(N, 4, 2)`` or grasps ``(N, 5)``.
        ground_truths: ``N`` arrays of the image's positive rectangles, ``(M_i, 4, 2)`` or ``(M_i, 5)``,
            ``M_i >= 1``.
        angle_threshold_deg: a ground truth is considered only when the opening angles differ (mod pi)
            by strictly less than this.

    Returns:
        ``(N,)`` float: the best Jaccard index, 0 where no ground truth is within the angle threshold.
        The rectangle metric at threshold ``j`` is ``best > j``, so one call scores every threshold.
    """
    _check_thresholds(None, angle_threshold_deg)
    return _best_jaccard(predictions, ground_truths, angle_threshold_deg, ())


def _best_jaccard(predictions: np.ndarray, ground_truths: Sequence[np.ndarray], angle_threshold_deg: float,
                  thresholds: Sequence[float]) -> np.ndarray:
    """:func:`best_jaccard_within_angle`, the pairs within :data:`BORDERLINE` of one of ``thresholds``
    recomputed on the careful path."""
    predicted, truths, owner = _pair_up(predictions, ground_truths)
    if predicted.shape[0] == 0:
        return np.zeros(0)
    one_each = owner.shape[0] == predicted.shape[0]  # one ground truth per image: owner is 0, 1, 2, ...
    predicted_angle = opening_angle(predicted)
    close = opening_angle_difference(predicted_angle if one_each else predicted_angle[owner],
                                     opening_angle(truths)) < np.deg2rad(angle_threshold_deg)
    if close.all():  # no angle rejects: score every pair without gathering copies
        scores = jaccard(predicted if one_each else predicted[owner], truths)
    else:
        scores = np.zeros(truths.shape[0])
        scores[close] = jaccard(predicted[owner[close]], truths[close])
    if len(thresholds):
        borderline = np.zeros(scores.shape, dtype=bool)
        for threshold in thresholds:
            borderline |= np.abs(scores - threshold) <= BORDERLINE
        borderline &= close
        if borderline.any():
            pairs = np.flatnonzero(borderline)
            scores[pairs] = jaccard_careful(predicted[owner[pairs]], truths[pairs])
    first_of_image = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])  # every image has a ground truth
    return np.maximum.reduceat(scores, first_of_image)


def rectangle_metric(
    predictions: np.ndarray,
    ground_truths: Sequence[np.ndarray],
    *,
    jaccard_threshold: float = STANDARD_JACCARD_THRESHOLD,
    angle_threshold_deg: float = STANDARD_ANGLE_THRESHOLD_DEG,
) -> np.ndarray:
    """Whether each image's top-1 prediction is a correct grasp under the rectangle metric.

    Args:
        predictions: one rectangle per image, corners ``(N, 4, 2)`` in pixels (or grasps ``(N, 5)``).
        ground_truths: ``N`` arrays, the positive rectangles of each image, ``(M_i, 4, 2)`` (or
            ``(M_i, 5)``). An image without positives (``M_i == 0``) raises ``ValueError``: the caller
            must drop unscorable images and report them.
        jaccard_threshold: Jaccard index the match must exceed (strictly), in ``[0, 1)``.
        angle_threshold_deg: angle difference (mod pi) the match must stay strictly below, in degrees.

    Returns:
        ``(N,)`` bool: correct iff ANY ground truth has angle difference ``< angle_threshold_deg`` AND
        Jaccard index ``> jaccard_threshold``. Its mean is the accuracy of the thesis's tables.
    """
    _check_thresholds(jaccard_threshold, angle_threshold_deg)
    best = _best_jaccard(predictions, ground_truths, angle_threshold_deg, (jaccard_threshold,))
    return best > jaccard_threshold


def rectangle_metric_at_thresholds(
    predictions: np.ndarray,
    ground_truths: Sequence[np.ndarray],
    *,
    jaccard_thresholds: Sequence[float] = THESIS_JACCARD_THRESHOLDS,
    angle_threshold_deg: float = STANDARD_ANGLE_THRESHOLD_DEG,
) -> dict[float, np.ndarray]:
    """:func:`rectangle_metric` at several Jaccard thresholds from one geometry pass: threshold -> ``(N,)`` bool."""
    for threshold in jaccard_thresholds:
        _check_thresholds(threshold, angle_threshold_deg)
    best = _best_jaccard(predictions, ground_truths, angle_threshold_deg, tuple(jaccard_thresholds))
    return {float(threshold): best > threshold for threshold in jaccard_thresholds}


def rectangle_metric_matrix(
    predictions: np.ndarray,
    ground_truths: np.ndarray,
    *,
    jaccard_threshold: float = STANDARD_JACCARD_THRESHOLD,
    angle_threshold_deg: float = STANDARD_ANGLE_THRESHOLD_DEG,
) -> np.ndarray:
    """Match of every prediction with every ground truth of one image (e.g. for top-k evaluation).

    Args:
        predictions: ``P`` rectangles, corners ``(P, 4, 2)`` or grasps ``(P, 5)``.
        ground_truths: ``G`` rectangles, corners ``(G, 4, 2)`` or grasps ``(G, 5)``.

    Returns:
        ``(P, G)`` bool: angle difference ``< angle_threshold_deg`` and Jaccard ``> jaccard_threshold``.
        All ``P * G`` pairs are flattened into one vectorised call; ``matrix.any(axis=1)`` of a single
        prediction equals :func:`rectangle_metric`.
    """
    _check_thresholds(jaccard_threshold, angle_threshold_deg)
    predicted = as_rectangle_corners(predictions, "predictions")
    truths = as_rectangle_corners(ground_truths, "ground_truths")
    close = opening_angle_difference(opening_angle(predicted)[:, None], opening_angle(truths)[None, :]) < np.deg2rad(
        angle_threshold_deg
    )
    rows, cols = np.nonzero(close)
    matches = np.zeros(close.shape, dtype=bool)
    scores = jaccard(predicted[rows], truths[cols])
    borderline = np.flatnonzero(np.abs(scores - jaccard_threshold) <= BORDERLINE)
    if borderline.size:
        scores[borderline] = jaccard_careful(predicted[rows[borderline]], truths[cols[borderline]])
    matches[rows, cols] = scores > jaccard_threshold
    return matches
