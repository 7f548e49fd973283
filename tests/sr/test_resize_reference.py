"""The faster MATLAB bicubic gives bit-identical outputs to the code before issue 16.

The reference is a frozen copy of ``graspsr_lib/sr/resize.py`` at commit 2bcd763
(``tests/sr/frozen/resize_2bcd763.py``). Compared as raw bits (``-0.0`` differs from ``0.0``, NaN
payloads count).
"""
from __future__ import annotations

import numpy as np
import pytest

from graspsr_lib.sr.resize import imresize, imresize_uint8
from tests.sr.frozen import resize_2bcd763 as reference


def _bits(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array)
    return array.view(np.uint8 if array.dtype == np.uint8 else np.uint64)


def assert_bitwise_equal(new: np.ndarray, old: np.ndarray) -> None:
    assert new.shape == old.shape and new.dtype == old.dtype
    np.testing.assert_array_equal(_bits(new), _bits(old))


@pytest.fixture(scope="module")
def image_2k() -> np.ndarray:
    """A DIV2K-sized uint8 RGB image (random pixels, as the benchmark's)."""
    return np.random.default_rng(0).integers(0, 256, (1356, 2040, 3), dtype=np.uint8)


@pytest.mark.parametrize("scale", [0.5, 0.25])
def test_2k_down_float_and_uint8_bitwise(image_2k: np.ndarray, scale: float) -> None:
    assert_bitwise_equal(imresize(image_2k, scale), reference.imresize(image_2k, scale))
    assert_bitwise_equal(imresize_uint8(image_2k, scale), reference.imresize_uint8(image_2k, scale))


@pytest.mark.parametrize(
    ("shape", "kwargs"),
    [
        ((37, 53, 3), {"scale": 0.5}),
        ((37, 53, 3), {"scale": 1 / 3}),
        ((37, 53), {"scale": 2.0}),
        ((40, 31, 3), {"output_shape": (13, 29)}),  # different scales per axis: columns first
        ((9, 7, 1), {"scale": 0.25}),  # fewer pixels than taps: many taps fold onto one
        ((24, 24, 4), {"scale": 0.5, "kernel": "triangle"}),
        ((24, 24, 3), {"scale": 0.5, "antialiasing": False}),
        ((30, 20, 3), {"scale": 1.0 / 8.0}),
    ],
)
def test_small_images_all_paths_bitwise(shape: tuple[int, ...], kwargs: dict) -> None:
    rng = np.random.default_rng(len(shape) + shape[0])
    pixels = rng.integers(0, 256, shape, dtype=np.uint8)
    pixels[:3] = 0  # black rows: products of 0 with negative weights (signed zeros)
    assert_bitwise_equal(imresize(pixels, **kwargs), reference.imresize(pixels, **kwargs))
    assert_bitwise_equal(imresize_uint8(pixels, **kwargs), reference.imresize_uint8(pixels, **kwargs))
    floats = rng.normal(0.0, 1.0, shape)
    floats[0] = -0.0
    assert_bitwise_equal(imresize(floats, **kwargs), reference.imresize(floats, **kwargs))
    unusual = floats.copy()
    unusual[shape[0] // 2, 1] = np.inf  # zero weights times inf give NaN in the sparse product: kept
    unusual[1, shape[1] // 2] = np.nan
    assert_bitwise_equal(imresize(unusual, **kwargs), reference.imresize(unusual, **kwargs))
