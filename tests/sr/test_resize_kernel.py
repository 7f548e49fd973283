"""The compiled MATLAB imresize (issue 16 item 5) gives the bits of the scipy one in graspsr_lib.sr.resize."""
from __future__ import annotations

import numba
import numpy as np
import pytest

from graspsr_lib.sr.resize import imresize, imresize_uint8
from graspsr_lib.sr.resize_kernel import imresize_compiled, imresize_uint8_compiled

CALLS = [dict(scale=0.5), dict(scale=0.25), dict(scale=1 / 3), dict(scale=0.125), dict(scale=2.0),
         dict(scale=3.0, antialiasing=False), dict(output_shape=(20, 31)), dict(output_shape=(90, 13)),
         dict(scale=0.5, kernel="triangle"), dict(scale=0.7, kernel="box")]
SHAPES = [(37, 53, 3), (64, 48), (17, 29, 1), (40, 41, 4)]


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(
        np.ascontiguousarray(a).view(np.uint8), np.ascontiguousarray(b).view(np.uint8))


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("call", CALLS, ids=lambda c: "-".join(f"{k}={v}" for k, v in c.items()))
def test_float_and_uint8_routes_give_the_same_bits(shape: tuple[int, ...], call: dict) -> None:
    rng = np.random.default_rng(len(shape) * 100 + shape[0])
    pixels = rng.integers(0, 256, shape, dtype=np.uint8)
    floats = rng.normal(100.0, 80.0, shape)  # negative values and values over 255 too
    for image in (pixels, floats, floats.astype(np.float32), pixels.astype(np.int16)):
        assert _same_bits(imresize(image, **call), imresize_compiled(image, **call)), image.dtype
    assert _same_bits(imresize_uint8(pixels, **call), imresize_uint8_compiled(pixels, **call))


def test_non_finite_values_spread_as_in_the_scipy_route() -> None:
    image = np.random.default_rng(1).random((30, 40, 3)) * 255
    image[3, 5, 1], image[20, 30, 0] = np.nan, np.inf
    expected, compiled = imresize(image, 0.5), imresize_compiled(image, 0.5)
    np.testing.assert_array_equal(np.isnan(expected), np.isnan(compiled))
    np.testing.assert_array_equal(expected[~np.isnan(expected)], compiled[~np.isnan(compiled)])
    assert np.isnan(compiled).any()  # the stored zero weights were kept, so 0 * inf spreads as there


def test_the_result_does_not_depend_on_the_thread_count() -> None:
    image = np.random.default_rng(2).integers(0, 256, (120, 90, 3), dtype=np.uint8)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = imresize_compiled(image, 0.5), imresize_uint8_compiled(image, 0.25)
        numba.set_num_threads(before)
        many = imresize_compiled(image, 0.5), imresize_uint8_compiled(image, 0.25)
    finally:
        numba.set_num_threads(before)
    assert all(_same_bits(a, b) for a, b in zip(one, many))


def test_bad_input_gets_the_scipy_routes_errors() -> None:
    image = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(TypeError, match="expected a uint8 image"):
        imresize_uint8_compiled(image.astype(np.float32), 0.5)
    with pytest.raises(ValueError, match="give exactly one of scale or output_shape"):
        imresize_compiled(image)
    with pytest.raises(ValueError, match="scale must be a positive finite number"):
        imresize_compiled(image, -1.0)
    with pytest.raises(ValueError, match=r"expected an \(H, W\) or \(H, W, C\) image"):
        imresize_compiled(np.zeros((2, 2, 2, 2)), 0.5)
