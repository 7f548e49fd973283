"""Augmentation: labels follow the pixels, identity reproduces the evaluation crop, angles turn as they should."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from graspsr_lib.grasp.augment import (
    AugmentConfig,
    augmented_sample,
    random_transform,
    transform_rectangles,
    window_transform,
)
from graspsr_lib.grasp.crop import RESIZED_SIZE_PX, crop_sample, evaluation_crop
from graspsr_lib.grasp.rectangles import angle_difference, corners_to_grasp, grasp_to_corners, jaccard


def _scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A textured 640x480 image with one bright rotated bar, its depth, and the bar's rectangle (1, 4, 2)."""
    rng = np.random.default_rng(seed)
    rgb = (rng.random((480, 640, 3)) * 60).astype(np.uint8)
    grasp = np.array([[300.0, 260.0, math.radians(25.0), 90.0, 30.0]])
    corners = grasp_to_corners(grasp)
    cv2.fillPoly(rgb, [np.round(corners[0] - 0.5).astype(np.int32)], (255, 255, 255))
    depth = np.full((480, 640), 1.0, np.float32)
    depth[rgb[..., 0] == 255] = 0.95
    return rgb, depth, corners


def _bright_mask_iou(sample) -> float:
    """Jaccard of the bright pixels of the warped image with the warped rectangle's filled polygon."""
    drawn = np.zeros(sample.rgb.shape[:2], np.uint8)
    cv2.fillPoly(drawn, [np.round(sample.positives[0] - 0.5).astype(np.int32)], 1)
    bright = sample.rgb[..., 0] > 160
    return float((bright & (drawn > 0)).sum() / (bright | (drawn > 0)).sum())


def test_identity_transform_reproduces_the_evaluation_crop() -> None:
    rgb, depth, corners = _scene()
    for output in (None, RESIZED_SIZE_PX):
        window = evaluation_crop(rgb.shape[:2], output_size=output)
        expected = crop_sample(rgb, depth, corners, np.zeros((0, 4, 2)), window)
        got = augmented_sample(rgb, depth, corners, np.zeros((0, 4, 2)), window_transform(window))
        np.testing.assert_array_equal(got.rgb, expected.rgb)
        np.testing.assert_allclose(got.positives, expected.positives, atol=1e-9)
        no_aug = random_transform(np.random.default_rng(3), rgb.shape[:2], output_size=output, config=AugmentConfig.none())
        np.testing.assert_array_equal(augmented_sample(rgb, depth, corners, corners[:0], no_aug).rgb, expected.rgb)


@pytest.mark.parametrize("seed", range(6))
def test_rectangles_follow_the_pixels(seed: int) -> None:
    rgb, depth, corners = _scene()
    transform = random_transform(np.random.default_rng(seed), rgb.shape[:2], config=AugmentConfig(translation_px=30))
    sample = augmented_sample(rgb, depth, corners, corners[:0], transform)
    assert len(sample.positives) == 1
    assert _bright_mask_iou(sample) > 0.9
    # depth moved with the bar (nearest interpolation keeps the two values only)
    assert set(np.unique(sample.depth)) <= {np.float32(0.95), np.float32(1.0)}
    assert (sample.depth[sample.rgb[..., 0] > 250] == np.float32(0.95)).mean() > 0.95


def test_angle_turns_with_rotation_and_mirrors_with_flip() -> None:
    rgb, depth, corners = _scene()
    theta = corners_to_grasp(corners)[0, 2]
    for _ in range(20):
        rng = np.random.default_rng(_)
        transform = random_transform(rng, rgb.shape[:2], config=AugmentConfig(translation_px=0))
        mapped, dropped = transform_rectangles(corners, transform)
        got = corners_to_grasp(mapped)[0]
        expected = -(theta + transform.rotation_rad) if transform.flipped else theta + transform.rotation_rad
        assert angle_difference(np.array(got[2]), np.array(expected)) < 1e-9
        np.testing.assert_allclose(got[3:], [90.0, 30.0], atol=1e-9)  # similarity: sizes kept at 360


def test_resized_training_crop_scales_sizes() -> None:
    rgb, depth, corners = _scene()
    transform = random_transform(np.random.default_rng(1), rgb.shape[:2], output_size=RESIZED_SIZE_PX)
    sample = augmented_sample(rgb, depth, corners, corners[:0], transform)
    assert sample.rgb.shape == (224, 224, 3) and sample.depth.shape == (224, 224)
    np.testing.assert_allclose(corners_to_grasp(sample.positives)[0, 3:], np.array([90.0, 30.0]) * 224 / 360, atol=1e-9)
    assert _bright_mask_iou(sample) > 0.85


def test_round_trip_and_determinism() -> None:
    rgb, _, corners = _scene()
    a = random_transform(np.random.default_rng(7), rgb.shape[:2])
    b = random_transform(np.random.default_rng(7), rgb.shape[:2])
    np.testing.assert_array_equal(a.matrix, b.matrix)
    np.testing.assert_allclose(a.to_image(a.to_crop(corners)), corners, atol=1e-9)
    back = a.to_image(transform_rectangles(corners, a)[0])
    assert jaccard(back, corners)[0] > 1 - 1e-9


def test_rectangles_leaving_the_crop_are_dropped_and_counted() -> None:
    far = grasp_to_corners(np.array([[20.0, 20.0, 0.0, 10.0, 5.0], [320.0, 240.0, 0.0, 10.0, 5.0]]))
    window = evaluation_crop((480, 640))
    kept, dropped = transform_rectangles(far, window_transform(window))
    assert dropped == 1 and len(kept) == 1


@pytest.mark.parametrize(
    "kwargs, match",
    [({"rotation_deg": 200.0}, "rotation_deg"), ({"rotation_deg": -1.0}, "rotation_deg"),
     ({"translation_px": -3}, "translation_px"), ({"translation_px": 2.5}, "translation_px")],
)
def test_bad_config(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        AugmentConfig(**kwargs)
