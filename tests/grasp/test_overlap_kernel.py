"""The compiled rectangle metric (overlap_kernel, metric_compiled) against today's numpy code."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from graspsr_lib.grasp import metric
from graspsr_lib.grasp.metric_compiled import (
    best_jaccard_within_angle_compiled,
    rectangle_metric_at_thresholds_compiled,
    rectangle_metric_compiled,
    rectangle_metric_flat,
)
from graspsr_lib.grasp.metric_mixes import benchmark_mix, grasps, hard_mix, near
from graspsr_lib.grasp.overlap_kernel import jaccard_compiled
from graspsr_lib.grasp.rectangles import grasp_to_corners, jaccard
from graspsr_lib.paths import REPO_ROOT

PAIRS = 20_000


def _square(x0: float, y0: float, side: float) -> np.ndarray:
    return np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]], dtype=float)


@pytest.fixture(scope="module", params=["benchmark", "hard"])
def mix(request) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(16)
    return benchmark_mix(rng, PAIRS) if request.param == "benchmark" else hard_mix(rng, PAIRS)


def test_hard_mix_has_what_it_promises() -> None:
    predictions, truths = hard_mix(np.random.default_rng(16), PAIRS)
    scores = jaccard(predictions, truths)
    close = metric.rectangle_metric(predictions, list(truths[:, None]), jaccard_threshold=0.0)
    assert (scores == 0).mean() > 0.2 and (scores == 1).mean() > 0.05
    assert np.isclose(scores, 0.25, atol=1e-15).sum() > 100
    assert (~close & (scores > 0.25)).sum() > 500  # overlapping angle rejects


def test_jaccard_compiled_matches_numpy(mix) -> None:
    predictions, truths = mix
    expected = jaccard(predictions, truths)
    got = jaccard_compiled(predictions, truths)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("threshold", [0.0, 0.25, 0.3, 1 / 3])
def test_rectangle_metric_identical_booleans(mix, threshold: float) -> None:
    predictions, truths = mix
    one_each = [truth[None] for truth in truths]
    expected = metric.rectangle_metric(predictions, one_each, jaccard_threshold=threshold)
    got = rectangle_metric_compiled(predictions, one_each, jaccard_threshold=threshold)
    assert got.dtype == bool and got.shape == expected.shape
    assert np.array_equal(got, expected)
    offsets = np.arange(truths.shape[0] + 1)
    assert np.array_equal(rectangle_metric_flat(predictions, truths, offsets, jaccard_threshold=threshold), expected)


def test_thresholds_equal_to_a_fast_path_value_are_decided_on_the_careful_path(mix) -> None:
    predictions, truths = mix
    scores = jaccard(predictions[:50], truths[:50])
    one_each = [truth[None] for truth in truths[:2000]]
    for threshold in scores[(scores > 0) & (scores < 1)][:5]:
        assert np.array_equal(rectangle_metric_compiled(predictions[:2000], one_each, jaccard_threshold=threshold),
                              metric.rectangle_metric(predictions[:2000], one_each, jaccard_threshold=threshold))


def test_several_ground_truths_per_image_and_angle_threshold(mix) -> None:
    predictions, truths = mix
    rng = np.random.default_rng(3)
    counts = rng.integers(1, 5, predictions.shape[0] // 4)
    offsets = np.r_[0, np.cumsum(counts)]
    per_image = [truths[offsets[i]:offsets[i + 1]] for i in range(counts.size)]
    images = predictions[: counts.size]
    for angle in (30.0, 10.0, 90.0):
        expected = metric.best_jaccard_within_angle(images, per_image, angle_threshold_deg=angle)
        got = best_jaccard_within_angle_compiled(images, per_image, angle_threshold_deg=angle)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
        assert np.array_equal(rectangle_metric_compiled(images, per_image, angle_threshold_deg=angle),
                              metric.rectangle_metric(images, per_image, angle_threshold_deg=angle))
    at = rectangle_metric_at_thresholds_compiled(images, per_image)
    for threshold, expected in metric.rectangle_metric_at_thresholds(images, per_image).items():
        assert np.array_equal(at[threshold], expected)


def test_other_input_forms_take_the_numpy_conversion() -> None:
    rng = np.random.default_rng(5)
    truth_grasps = grasps(rng, 200)
    predictions = near(rng, truth_grasps)
    forms = [list(truth_grasps[:, None]), [g[None].tolist() for g in grasp_to_corners(truth_grasps)],
             [np.round(c[None]).astype(np.int32) for c in grasp_to_corners(truth_grasps)],
             [np.asfortranarray(c[None].repeat(2, 0)) for c in grasp_to_corners(truth_grasps)]]
    for ground_truths in forms:
        assert np.array_equal(rectangle_metric_compiled(predictions, ground_truths),
                              metric.rectangle_metric(predictions, ground_truths))


def test_hand_made_cases() -> None:
    square = _square(0, 0, 10)
    assert jaccard_compiled(square, square) == pytest.approx(1.0, abs=1e-15)
    assert jaccard_compiled(square, _square(20, 0, 10)) == 0.0
    assert jaccard_compiled(square, _square(10, 0, 10)) == pytest.approx(0.0, abs=1e-15)  # shared edge
    assert jaccard_compiled(square, _square(2, 2, 5)) == pytest.approx(25 / 100, abs=1e-15)  # contained
    assert jaccard_compiled(square, _square(6, 0, 10)) == pytest.approx(0.25, abs=1e-15)
    crossing = grasp_to_corners(np.array([[50.0, 50.0, 0.0, 40.0, 10.0], [50.0, 50.0, np.pi / 2, 40.0, 10.0]]))
    assert jaccard_compiled(crossing[0], crossing[1]) == pytest.approx(100 / 700, abs=1e-12)
    degenerate = grasp_to_corners(np.array([50.0, 50.0, 0.3, 0.0, 10.0]))
    assert jaccard_compiled(degenerate, degenerate) == 0.0
    # exactly 0.25 is not > 0.25; a 30 degree turn is not < 30 degrees
    assert not rectangle_metric_compiled(square[None], [square[None] + [6, 0]])[0]
    turned = grasp_to_corners(np.array([[50.0, 50.0, 0.0, 40.0, 20.0], [50.0, 50.0, np.pi / 6, 40.0, 20.0]]))
    expected = metric.rectangle_metric(turned[:1], [turned[1:]])
    assert np.array_equal(rectangle_metric_compiled(turned[:1], [turned[1:]]), expected)
    assert rectangle_metric_compiled(np.zeros((0, 4, 2)), []).shape == (0,)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: rectangle_metric_compiled(np.zeros((2, 3)), [np.zeros((1, 4, 2))] * 2), "predictions: expected corners"),
        (lambda: rectangle_metric_compiled(np.zeros((2, 4, 2)), [np.zeros((1, 4, 2))]), "ground_truths: expected one"),
        (lambda: rectangle_metric_compiled(np.zeros((2, 4, 2)), [np.zeros((1, 4, 2)), np.zeros((0, 4, 2))]),
         r"ground_truths\[1\]: image 1 has no positive rectangle"),
        (lambda: rectangle_metric_compiled(np.zeros((1, 4, 2)), [np.full((1, 4, 2), np.nan)]),
         r"ground_truths\[0\]: expected finite values"),
        (lambda: rectangle_metric_compiled(np.zeros((1, 4, 2)), [np.zeros((1, 4, 2))], jaccard_threshold=1.0),
         "jaccard_threshold: expected a fraction"),
        (lambda: rectangle_metric_compiled(np.zeros((1, 4, 2)), [np.zeros((1, 4, 2))], angle_threshold_deg=0),
         "angle_threshold_deg: expected degrees"),
        (lambda: rectangle_metric_flat(np.zeros((2, 4, 2)), np.zeros((2, 4, 2)), [0, 2, 2]),
         "offsets: image 1 has no positive rectangle"),
        (lambda: rectangle_metric_flat(np.zeros((2, 4, 2)), np.zeros((2, 4, 2)), [0, 1]), r"offsets: expected integers"),
        (lambda: jaccard_compiled(np.zeros((3, 4, 2)), np.zeros((2, 4, 2))), "a and b: expected corners"),
        (lambda: jaccard_compiled(np.zeros((3, 4)), np.zeros((3, 4, 2))), r"a: expected shape \(\.\.\., 4, 2\)"),
    ],
)
def test_errors_name_the_parameter(call, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        call()


def test_non_convex_quads_raise_like_numpy() -> None:
    bow_tie = np.array([[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]])
    square = _square(0, 0, 10)
    with pytest.raises(ValueError, match=r"b: the quad of pair \(1,\) is not convex"):
        jaccard_compiled(np.stack([square, square]), np.stack([square, bow_tie]))
    with pytest.raises(ValueError, match="not convex"):
        metric.rectangle_metric(square[None], [bow_tie[None]])
    with pytest.raises(ValueError, match=r"ground_truths\[0\]\[1\]: the quad is not convex"):
        rectangle_metric_compiled(square[None], [np.stack([square, bow_tie])])


def test_missing_numba_names_the_pin() -> None:
    probe = "import sys; sys.modules['numba'] = None; import graspsr_lib.grasp.overlap_kernel"
    result = subprocess.run([sys.executable, "-c", probe], cwd=REPO_ROOT, capture_output=True, text=True,
                            env={"PYTHONPATH": str(REPO_ROOT), "PATH": ""})
    assert result.returncode != 0
    assert "ImportError" in result.stderr and "numba==0.68.1" in result.stderr
