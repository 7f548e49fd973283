"""The fast exact rectangle metric gives the same booleans as the code before issue 16.

The references are frozen copies of ``graspsr_lib/grasp/rectangles.py`` and ``metric.py`` at commit
2bcd763 (before issue 16) and at a0bc012 (before the fast overlap path, ``graspsr_lib/grasp/overlap.py``),
in ``tests/grasp/frozen/``. Two mixes of 200 k pairs: the benchmark's (every pair overlaps and is
within 29 degrees: ``benchmarks/bench_rectangle_metric.py``) and a harder one with angle rejects,
disjoint pairs, identical rectangles, shared and touching edges (collinear edges, the careful path).
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from graspsr_lib import paths
from graspsr_lib.grasp.metric import (
    best_jaccard_within_angle,
    rectangle_metric,
    rectangle_metric_at_thresholds,
    rectangle_metric_matrix,
)
from graspsr_lib.grasp.rectangles import corners_to_grasp, grasp_to_corners, jaccard
from tests.grasp.frozen import metric_2bcd763 as reference
from tests.grasp.frozen import metric_a0bc012 as today
from tests.grasp.frozen.rectangles_2bcd763 import jaccard as reference_jaccard
from tests.grasp.frozen.rectangles_a0bc012 import jaccard as today_jaccard

N_PAIRS = 200_000


def _benchmark_module():
    path = Path(paths.REPO_ROOT) / "benchmarks" / "bench_rectangle_metric.py"
    spec = importlib.util.spec_from_file_location("bench_rectangle_metric_for_tests", path)
    module = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def benchmark_mix() -> tuple[np.ndarray, np.ndarray]:
    """(predictions, ground truths) corners ``(200000, 4, 2)`` drawn as the benchmark draws them."""
    bench = _benchmark_module()
    rng = np.random.default_rng(0)
    truths = grasp_to_corners(bench.grasps(rng, N_PAIRS))
    predictions = grasp_to_corners(bench.near(rng, corners_to_grasp(truths)))
    return predictions, truths


def _hard_mix(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``(n, 4, 2)`` x 2: angle rejects, far and disjoint pairs, exact copies, reversed and rolled
    corner orders, axis-aligned boxes sharing or touching edges, and nested pairs sharing the centre."""
    rng = np.random.default_rng(seed)
    first = np.stack([rng.uniform(100, 540, n), rng.uniform(100, 380, n), rng.uniform(0, np.pi, n),
                      rng.uniform(12, 100, n), rng.uniform(8, 50, n)], axis=-1)
    second = first.copy()
    second[:, :2] += rng.normal(0.0, 20.0, (n, 2))  # some far enough to be disjoint
    second[:, 2] += np.deg2rad(rng.uniform(-90, 90, n))  # about a third beyond 30 degrees
    second[:, 3:] *= rng.uniform(0.5, 2.0, (n, 2))
    kind = rng.integers(0, 10, n)
    second[kind == 0] = first[kind == 0]  # identical
    nested = kind == 1
    second[nested, 3:] = first[nested, 3:] * rng.uniform(0.3, 1.0, (nested.sum(), 1))
    second[nested, :3] = first[nested, :3]
    axis = kind == 2  # axis-aligned, integer corners: exactly collinear or touching edges
    first[axis, 2] = 0.0
    second[axis, 2] = rng.choice([0.0, np.pi / 2], axis.sum())
    first[axis, :2] = np.round(first[axis, :2])
    first[axis, 3:] = 2 * rng.integers(4, 40, (axis.sum(), 2))
    second[axis, :2] = first[axis, :2] + rng.integers(-40, 41, (axis.sum(), 2))
    second[axis, 3:] = 2 * rng.integers(4, 40, (axis.sum(), 2))
    a, b = grasp_to_corners(first), grasp_to_corners(second)
    a[axis], b[axis] = np.round(a[axis]), np.round(b[axis])
    flip = rng.random(n) < 0.5
    a[flip] = a[flip][:, ::-1]
    roll = rng.integers(0, 4, n)
    b = np.take_along_axis(b, ((np.arange(4)[None] + roll[:, None]) % 4)[:, :, None], axis=1)
    return a, b


def test_benchmark_mix_same_booleans_as_before(benchmark_mix: tuple[np.ndarray, np.ndarray]) -> None:
    predictions, truths = benchmark_mix
    one_each = [truth[None] for truth in truths]
    new = rectangle_metric(predictions, one_each)
    old = reference.rectangle_metric(predictions, one_each)
    assert new.shape == (N_PAIRS,) and 0.9 < new.mean() < 1.0
    np.testing.assert_array_equal(new, old)
    np.testing.assert_array_equal(new, today.rectangle_metric(predictions, one_each))
    np.testing.assert_allclose(jaccard(predictions, truths), today_jaccard(predictions, truths), rtol=0, atol=1e-12)
    np.testing.assert_allclose(jaccard(predictions, truths), reference_jaccard(predictions, truths),
                               rtol=0, atol=1e-12)


def test_benchmark_mix_five_per_image_and_all_thresholds(benchmark_mix: tuple[np.ndarray, np.ndarray]) -> None:
    predictions, truths = benchmark_mix
    grouped = list(truths[: N_PAIRS // 4].reshape(-1, 5, 4, 2))
    firsts = predictions[: N_PAIRS // 4 : 5]
    new = rectangle_metric_at_thresholds(firsts, grouped)
    old = reference.rectangle_metric_at_thresholds(firsts, grouped)
    assert new.keys() == old.keys()
    for threshold in new:
        np.testing.assert_array_equal(new[threshold], old[threshold])


def test_hard_mix_same_booleans_and_scores_as_before() -> None:
    a, b = _hard_mix(N_PAIRS, seed=5)
    one_each = [truth[None] for truth in b]
    old_scores = reference.best_jaccard_within_angle(a, one_each)
    new_scores = best_jaccard_within_angle(a, one_each)
    rejected = reference_jaccard(a, b) > 0  # overlapping pairs that the angle test turns away
    rejected &= old_scores == 0
    assert rejected.mean() > 0.2, "the mix should hold many angle rejects"
    assert (reference_jaccard(a, b) == 0).mean() > 0.05, "the mix should hold disjoint or touching pairs"
    np.testing.assert_allclose(new_scores, old_scores, rtol=0, atol=1e-12)
    np.testing.assert_allclose(new_scores, today.best_jaccard_within_angle(a, one_each), rtol=0, atol=1e-12)
    for threshold in (0.25, 0.3, 0.35, 0.4):
        ours = rectangle_metric(a, one_each, jaccard_threshold=threshold)
        np.testing.assert_array_equal(ours, reference.rectangle_metric(a, one_each, jaccard_threshold=threshold))
        np.testing.assert_array_equal(ours, today.rectangle_metric(a, one_each, jaccard_threshold=threshold))
    np.testing.assert_allclose(jaccard(a, b), reference_jaccard(a, b), rtol=0, atol=1e-12)
    np.testing.assert_allclose(jaccard(a, b), today_jaccard(a, b), rtol=0, atol=1e-12)


def test_hard_mix_takes_both_paths() -> None:
    """The hard mix exercises the fast overlap path and the careful path it hands pairs back to."""
    from graspsr_lib.grasp.overlap import jaccard_settled

    a, b = _hard_mix(20_000, seed=7)
    _, settled = jaccard_settled(a, b)
    assert 0.5 < settled.mean() < 0.999, "both paths should carry many pairs"


def test_matrix_form_same_as_before() -> None:
    a, b = _hard_mix(3000, seed=6)
    np.testing.assert_array_equal(rectangle_metric_matrix(a[:60], b[:50]),
                                  reference.rectangle_metric_matrix(a[:60], b[:50]))
