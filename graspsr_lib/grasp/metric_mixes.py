"""Seeded mixes of prediction / ground-truth rectangle pairs for checking and timing the rectangle metric.

:func:`benchmark_mix` is the mix of ``benchmarks/bench_rectangle_metric.py`` (every pair overlaps and is
within 29 degrees); :func:`hard_mix` adds what the benchmark mix never contains: angle rejects, pairs at
exactly 30 degrees, disjoint pairs, identical, contained, zero-area and exactly touching rectangles, and
integer boxes whose Jaccard index equals a threshold exactly. Corners ``(n, 4, 2)`` in pixels.
"""
from __future__ import annotations

import numpy as np

from graspsr_lib.grasp.rectangles import corners_to_grasp, grasp_to_corners

HARD_MIX = {
    "near_any_angle": "a benchmark-mix pair but the angle turned by a uniform angle in (-90, 90) degrees "
    "(about a third are angle rejects)",
    "exactly_30_deg": "a benchmark-mix pair turned by exactly pi/6 (the angle test's threshold)",
    "far": "ground truth and prediction drawn independently over the image (mostly disjoint)",
    "identical": "the prediction is a copy of the ground truth",
    "contained": "the prediction is the ground truth scaled by 0.3-0.9 about its centre",
    "zero_area": "w = 0 or h = 0 in the prediction, the ground truth or both",
    "touching": "integer axis-aligned boxes that share exactly an edge or a corner",
    "exact_threshold": "integer axis-aligned 10 x 10 px boxes shifted by 6, 5, 4 or 3 px (Jaccard 1/4, 1/3, "
    "3/7, 7/13 exactly)",
}
"""The parts of :func:`hard_mix`, in equal shares."""


def grasps(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` Cornell-like grasps ``(n, 5)`` ``[x, y, theta, w, h]`` in a 640 x 480 image (the benchmark's)."""
    return np.stack([rng.uniform(100, 540, n), rng.uniform(100, 380, n), rng.uniform(0, np.pi, n),
                     rng.uniform(20, 100, n), rng.uniform(10, 50, n)], axis=-1)


def near(rng: np.random.Generator, grasps_: np.ndarray, max_turn_deg: float = 29.0) -> np.ndarray:
    """Variants ``(n, 5)`` of ``grasps_``: centre moved within a 5 px disc, angle turned uniformly within
    ``(-max_turn_deg, max_turn_deg)``, w and h scaled by uniform factors in ``[0.8, 1.25]``."""
    n = grasps_.shape[0]
    radius = 5.0 * np.sqrt(rng.uniform(0, 1, n))
    direction = rng.uniform(0, 2 * np.pi, n)
    out = grasps_.copy()
    out[:, 0] += radius * np.cos(direction)
    out[:, 1] += radius * np.sin(direction)
    out[:, 2] += np.deg2rad(rng.uniform(-max_turn_deg, max_turn_deg, n))
    out[:, 3:] *= rng.uniform(0.8, 1.25, (n, 2))
    return out


def benchmark_mix(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(predictions, ground truths) ``(n, 4, 2)`` of the benchmark mix, drawn in the benchmark's order."""
    truths = grasp_to_corners(grasps(rng, n))
    return grasp_to_corners(near(rng, corners_to_grasp(truths))), truths


def _boxes(x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray) -> np.ndarray:
    """Axis-aligned boxes ``(n, 4, 2)`` with corners (x0, y0), (x1, y0), (x1, y1), (x0, y1)."""
    return np.stack([np.stack([x0, y0], -1), np.stack([x1, y0], -1), np.stack([x1, y1], -1),
                     np.stack([x0, y1], -1)], axis=-2).astype(np.float64)


def hard_mix(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(predictions, ground truths) ``(n, 4, 2)``: the parts of :data:`HARD_MIX` in equal shares, shuffled."""
    share = -(-n // len(HARD_MIX))
    parts = []
    base = grasps(rng, share)
    parts.append((near(rng, base, 90.0), base))
    turned = near(rng, base, 0.0)
    turned[:, 2] = base[:, 2] + np.pi / 6
    parts.append((turned, base))
    parts.append((grasps(rng, share), base))
    parts.append((base.copy(), base))
    contained = base.copy()
    contained[:, 3:] *= rng.uniform(0.3, 0.9, (share, 1))
    parts.append((contained, base))
    flat_prediction, flat_truth = near(rng, base), base.copy()
    which = rng.integers(0, 3, share)
    flat_prediction[which != 1, 3 + rng.integers(0, 2)] = 0.0
    flat_truth[which != 0, 3 + rng.integers(0, 2)] = 0.0
    parts.append((flat_prediction, flat_truth))
    as_corners = [(grasp_to_corners(p), grasp_to_corners(t)) for p, t in parts]
    x0, y0 = rng.integers(0, 500, share), rng.integers(0, 400, share)
    w, h = rng.integers(1, 60, share), rng.integers(1, 40, share)
    corner = rng.uniform(0, 1, share) < 0.25  # share a corner only, else an edge
    as_corners.append((_boxes(x0 + w, y0 + h * corner, x0 + 2 * w, y0 + h + h * corner), _boxes(x0, y0, x0 + w, y0 + h)))
    shift = rng.choice([3, 4, 5, 6], share)
    as_corners.append((_boxes(x0 + shift, y0, x0 + shift + 10, y0 + 10), _boxes(x0, y0, x0 + 10, y0 + 10)))
    predictions = np.concatenate([p for p, _ in as_corners])
    truths = np.concatenate([t for _, t in as_corners])
    order = rng.permutation(predictions.shape[0])[:n]
    return np.ascontiguousarray(predictions[order]), np.ascontiguousarray(truths[order])
