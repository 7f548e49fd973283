"""The low-resolution cameras: Chapter III's MATLAB-bicubic convention, the low-cost camera, the samples."""
from __future__ import annotations

import numpy as np
import pytest

from graspsr_lib.grasp.crop import CropWindow, CroppedSample
from graspsr_lib.sr.protocol import bicubic_downscale
from graspsr_lib.sr.resize import imresize
from graspsr_lib.sr_grasp import cameras as cm


def _crop(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(360, 360, 3), dtype=np.uint8)


@pytest.mark.parametrize("name, side", [("x2", 180), ("x4", 90)])
def test_downsampling_is_matlab_bicubic_of_the_crop(name: str, side: int) -> None:
    crop = _crop()
    camera = cm.camera_named(name)
    view = cm.camera_image(crop, camera)
    assert view.shape == (side, side, 3) and view.dtype == np.uint8
    np.testing.assert_array_equal(view, bicubic_downscale(crop, camera.scale))
    # on a smooth image, MATLAB imresize in float rounded once differs from per-pass rounding by <= 1 level
    y, x = np.mgrid[0:360, 0:360]
    smooth = np.stack([x * 0.5, y * 0.6, 128 + 60 * np.sin(x / 20.0)], axis=2).astype(np.uint8)
    difference = np.abs(cm.camera_image(smooth, camera).astype(int) - np.round(imresize(smooth, 1 / camera.scale)))
    assert difference.max() <= 1


def test_downsampling_is_antialiased() -> None:
    """A one-pixel checkerboard averages to mid grey (an aliasing resize would keep black or white)."""
    board = ((np.indices((360, 360)).sum(axis=0) % 2) * 255).astype(np.uint8)
    view = cm.camera_image(np.repeat(board[..., None], 3, axis=2), cm.camera_named("x4"))
    assert np.abs(view[5:-5, 5:-5].astype(int) - 128).max() <= 2


def test_x1_is_the_crop_and_bad_crops_are_refused() -> None:
    crop = _crop()
    np.testing.assert_array_equal(cm.camera_image(crop, cm.camera_named("x1")), crop)
    with pytest.raises(ValueError, match="expected uint8 \\(360, 360, 3\\)"):
        cm.camera_image(crop[:300], cm.camera_named("x2"))
    with pytest.raises(ValueError, match="scale"):
        cm.Camera("x3", 3)
    with pytest.raises(ValueError, match="low-cost camera is x4"):
        cm.Camera("cheap", 2, low_cost=True)


def test_low_cost_camera_is_seeded_per_image_and_blurs_and_adds_noise() -> None:
    crop = _crop()
    camera = cm.camera_named("low-cost")
    a = cm.camera_image(crop, camera, seed=1, image_id=7)
    np.testing.assert_array_equal(a, cm.camera_image(crop, camera, seed=1, image_id=7))
    assert not np.array_equal(a, cm.camera_image(crop, camera, seed=1, image_id=8))
    assert a.shape == (90, 90, 3)
    assert not np.array_equal(a, cm.camera_image(crop, cm.camera_named("x4")))
    flat = np.full((360, 360, 3), 100, np.uint8)
    noisy = cm.camera_image(flat, camera, seed=1, image_id=7)
    assert noisy.std() > 0.3  # noise on a flat image
    assert abs(noisy.mean() - 100) < 1.0  # no shift or blur changes a flat image's level


def test_low_resolution_sample_scales_the_rectangles() -> None:
    positives = np.array([[[100, 100], [140, 100], [140, 120], [100, 120]]], float)
    sample = CroppedSample(CropWindow(140, 60), _crop(), np.ones((360, 360), np.float32), positives,
                           np.zeros((0, 4, 2)), 0, 0)
    low = cm.low_resolution_sample(sample, np.zeros((90, 90, 3), np.uint8))
    np.testing.assert_allclose(low.positives, positives / 4)
    assert low.depth.shape == (90, 90) and low.window.output_size == 90
    with pytest.raises(ValueError, match="dividing 360"):
        cm.low_resolution_sample(sample, np.zeros((100, 100, 3), np.uint8))
