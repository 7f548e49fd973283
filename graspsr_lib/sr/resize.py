"""MATLAB-compatible ``imresize``: the resize behind every benchmark LR image.

The benchmark sets (Set5, Set14, B100, Urban100) and the DIV2K ``LR_bicubic`` files were made with
MATLAB's ``imresize(hr, 1/scale, 'bicubic')``. PIL, OpenCV and torch use other kernels or no
antialiasing, which moves PSNR by tenths of a dB, so this module re-implements MATLAB's algorithm:

* kernel ``cubic``: Keys' cubic convolution with a = -0.5 (support 4); ``triangle`` (support 2) and
  ``box`` (support 1) are MATLAB's bilinear and box kernels;
* when downscaling (scale < 1) with antialiasing, the kernel is stretched by 1/scale
  (``h(x) = scale * k(scale * x)``, support ``width / scale``);
* output pixel ``i`` (1-based) samples input coordinate ``u = i / scale + 0.5 * (1 - 1 / scale)``;
  the weights of each output pixel are normalised to sum to one;
* borders: symmetric padding (the edge pixel is repeated, ``a b c | c b a``);
* output size ``ceil(in * scale)`` per dimension; with ``output_shape``, ``scale = out / in``;
* the dimension with the smaller scale is resized first (MATLAB's ``sort(scale)``; rows on ties).

Units: :func:`imresize` returns float64 in the input's units: a uint8 image gives values in
[0, 255] (not [0, 1]) and a float image keeps its range. Nothing is rounded or clipped: callers
quantise, e.g. with :func:`graspsr_lib.sr.metrics.quantize_8bit`, which rounds like MATLAB's uint8
conversion.

MATLAB itself, given a uint8 image, returns uint8 and rounds after *each* dimension pass (the
intermediate image is uint8 too). :func:`imresize_uint8` reproduces that path. In the reference
subset, the official DIV2K ``0004x2.png`` and the Set5 x2/x3/x4 LR files match it bit for bit (the
float route with one final rounding differs by one grey level at 10-15% of their pixels), while the
Set5 x8 files match the float route bit for bit.

Each dimension is resized by one sparse (out, in) weight matrix built from the weights and index
matrices of MATLAB's ``contributions`` (``benchmarks/bench_matlab_bicubic.py`` times a 2K RGB image).
"""
from __future__ import annotations

import math
import numbers
from typing import Callable

import numpy as np
from scipy import sparse


Kernel = Callable[[np.ndarray], np.ndarray]


def cubic(x: np.ndarray) -> np.ndarray:
    """Keys' cubic convolution kernel with a = -0.5 (MATLAB's ``cubic``), support [-2, 2]."""
    ax = np.abs(x)
    ax2 = ax * ax
    ax3 = ax2 * ax
    return (1.5 * ax3 - 2.5 * ax2 + 1.0) * (ax <= 1) + (-0.5 * ax3 + 2.5 * ax2 - 4.0 * ax + 2.0) * (
        (ax > 1) & (ax <= 2)
    )


def triangle(x: np.ndarray) -> np.ndarray:
    """MATLAB's ``triangle`` (bilinear) kernel, support [-1, 1]."""
    return (x + 1.0) * ((x >= -1) & (x < 0)) + (1.0 - x) * ((x >= 0) & (x <= 1))


def box(x: np.ndarray) -> np.ndarray:
    """MATLAB's ``box`` kernel: 1 on [-0.5, 0.5), 0 elsewhere."""
    return ((x >= -0.5) & (x < 0.5)).astype(np.float64)


KERNELS: dict[str, tuple[Kernel, float]] = {
    "cubic": (cubic, 4.0),
    "triangle": (triangle, 2.0),
    "box": (box, 1.0),
}
"""Kernel name -> (kernel function, support width in input pixels at scale 1)."""

_SIZE_TOLERANCE = 1e-9


def output_size(in_length: int, scale: float) -> int:
    """``ceil(in_length * scale)`` as MATLAB, ignoring floating-point excess below 1e-9.

    The tolerance only matters where ``in_length * scale`` is an integer in exact arithmetic but
    lands just above it in floating point (e.g. ``1 / 3 * 3k``); MATLAB would add a spurious row.
    """
    exact = in_length * scale
    nearest = round(exact)
    if abs(exact - nearest) < _SIZE_TOLERANCE * max(1.0, abs(exact)):
        return int(nearest)
    return int(math.ceil(exact))


def contributions(
    in_length: int, out_length: int, scale: float, kernel: str = "cubic", antialiasing: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Weights and input indices of each output pixel along one dimension (MATLAB ``contributions``).

    Returns ``weights (out_length, P)`` float64 whose rows sum to one and ``indices (out_length, P)``
    int64, 0-based and already folded into ``[0, in_length)`` by symmetric padding, where
    ``P = ceil(support) + 2`` taps.
    """
    function, width = _kernel(kernel)
    if scale < 1 and antialiasing:
        def h(x: np.ndarray) -> np.ndarray:
            return scale * function(scale * x)

        width = width / scale
    else:
        h = function
    x = np.arange(1, out_length + 1, dtype=np.float64)
    u = x / scale + 0.5 * (1.0 - 1.0 / scale)
    left = np.floor(u - width / 2.0)
    taps = int(math.ceil(width)) + 2
    indices = left[:, None] + np.arange(taps, dtype=np.float64)[None, :]
    weights = h(u[:, None] - indices)
    weights = weights / weights.sum(axis=1, keepdims=True)
    mirror = np.concatenate([np.arange(in_length), np.arange(in_length)[::-1]])
    folded = mirror[np.mod(indices.astype(np.int64) - 1, 2 * in_length)]
    return weights, folded


def weight_matrix(
    in_length: int, out_length: int, scale: float, kernel: str = "cubic", antialiasing: bool = True
) -> sparse.csr_matrix:
    """Sparse ``(out_length, in_length)`` matrix ``M`` with ``resized = M @ signal`` along one axis.

    Taps that fold onto the same input pixel (at the borders) are summed.
    """
    weights, indices = contributions(in_length, out_length, scale, kernel, antialiasing)
    rows = np.repeat(np.arange(out_length), weights.shape[1])
    matrix = sparse.coo_matrix(
        (weights.ravel(), (rows, indices.ravel())), shape=(out_length, in_length)
    )
    return matrix.tocsr()


def imresize(
    image: np.ndarray,
    scale: float | None = None,
    output_shape: tuple[int, int] | None = None,
    *,
    kernel: str = "cubic",
    antialiasing: bool = True,
) -> np.ndarray:
    """Resize ``(H, W)`` or ``(H, W, C)`` exactly as MATLAB's ``imresize`` (see the module docstring).

    Give exactly one of ``scale`` (> 0, same for both axes; output ``ceil(H * scale), ceil(W * scale)``)
    or ``output_shape`` ``(H_out, W_out)`` (scale per axis ``H_out / H``, ``W_out / W``).
    Returns float64 in the input's units, unrounded and unclipped; uint8 input gives [0, 255] values.

    >>> imresize(np.full((4, 6), 7, np.uint8), 0.5).shape
    (2, 3)
    """
    array = _as_float_image(image)
    finite = np.issubdtype(np.asarray(image).dtype, np.integer)  # and so stays finite through both passes
    scales, out_shape = _scales_and_shape(array.shape[:2], scale, output_shape)
    result = array
    for axis in _dimension_order(scales):
        result = _resize_axis(result, axis, out_shape[axis], scales[axis], kernel, antialiasing, finite=finite)
    return result


def imresize_uint8(
    image: np.ndarray,
    scale: float | None = None,
    output_shape: tuple[int, int] | None = None,
    *,
    kernel: str = "cubic",
    antialiasing: bool = True,
) -> np.ndarray:
    """MATLAB's ``imresize`` on a uint8 image: uint8 out, rounded (half away, clipped) after each pass.

    Same arguments as :func:`imresize`; ``image`` must be uint8 ``(H, W)`` or ``(H, W, C)``.
    """
    array = np.asarray(image)
    if array.dtype != np.uint8:
        raise TypeError(f"imresize_uint8: expected a uint8 image, got dtype {array.dtype}")
    _as_float_image(array)  # the shape checks
    scales, out_shape = _scales_and_shape(array.shape[:2], scale, output_shape)
    result = array
    for axis in _dimension_order(scales):
        # each pass rounds to uint8, so the next pass (and its transposed copy) starts from uint8
        resized = _resize_axis(result, axis, out_shape[axis], scales[axis], kernel, antialiasing, finite=True)
        result = _round_to_uint8_inplace(resized)
    return result


def _round_to_uint8_inplace(values: np.ndarray) -> np.ndarray:
    """:func:`graspsr_lib.sr.metrics.quantize_8bit` of finite float64 ``values``, rounding in place.

    The same operations (clip to [0, 255], add 0.5, floor, cast), without new float arrays and
    without the NaN check: the values come from uint8 pixels and finite weights.
    """
    np.clip(values, 0.0, 255.0, out=values)
    values += 0.5
    np.floor(values, out=values)
    return values.astype(np.uint8)


def _dimension_order(scales: tuple[float, float]) -> list[int]:
    """Axes in MATLAB's order: smaller scale first, rows first on ties (a stable sort)."""
    return sorted(range(2), key=lambda axis: scales[axis])


def _resize_axis(
    array: np.ndarray, axis: int, out_length: int, scale: float, kernel: str, antialiasing: bool,
    *, finite: bool = False,
) -> np.ndarray:
    """``array`` (``(H, W)`` or ``(H, W, C)``, any real dtype) resized along ``axis``: float64.

    One sparse product ``weight_matrix(...) @ signal`` per call, with ``signal`` the image as
    ``(length along axis, everything else)``. For ``axis=1`` that is a transposed copy, made by moving
    whole pixels (one C-channel item each) rather than single values, several times faster. ``finite``
    (the caller knows every value is finite, e.g. from an integer image) lets the product drop the
    matrix's stored zero weights (the cubic's zero taps, a fifth of the work at x2): scipy adds
    ``weight * value`` for a row's entries in order onto +0, so adding ``0 * value`` (value finite)
    changes no bit of the sum; with inf or NaN it gives NaN, so otherwise the zeros are kept (float
    images are checked here).
    """
    signal = _axis_first_2d(array, axis)
    in_length = signal.shape[0]
    rest = array.shape[:axis] + array.shape[axis + 1:]
    matrix = weight_matrix(in_length, out_length, scale, kernel, antialiasing)
    signal = signal.astype(np.float64, copy=False)
    if finite or np.isfinite(signal).all():
        matrix.eliminate_zeros()
    resized = (matrix @ signal).reshape((out_length,) + rest)
    return np.moveaxis(resized, 0, axis)


def _axis_first_2d(array: np.ndarray, axis: int) -> np.ndarray:
    """``array`` ``(H, W, ...)`` as a C-contiguous ``(shape[axis], everything else)`` (a view where it can).

    ``axis=1`` transposes rows and columns of pixels: each pixel (its trailing values) moves as one
    fixed-size item (a NumPy void view), instead of an element-wise transposed copy.
    """
    array = np.ascontiguousarray(array)
    if axis == 0:
        return array.reshape(array.shape[0], -1)
    if axis != 1:
        raise ValueError(f"_axis_first_2d: axis must be 0 or 1, got {axis}")
    height, width = array.shape[:2]
    per_pixel = array.reshape(height, width, -1)
    pixel = np.dtype((np.void, per_pixel.shape[2] * array.itemsize))
    as_pixels = per_pixel.view(pixel).reshape(height, width)
    return np.ascontiguousarray(as_pixels.T).view(array.dtype).reshape(width, -1)


def _scales_and_shape(
    in_shape: tuple[int, ...], scale: float | None, output_shape: tuple[int, int] | None
) -> tuple[tuple[float, float], tuple[int, int]]:
    if (scale is None) == (output_shape is None):
        raise ValueError("imresize: give exactly one of scale or output_shape")
    if scale is not None:
        if isinstance(scale, bool) or not (
            isinstance(scale, numbers.Real) and math.isfinite(scale) and scale > 0
        ):
            raise ValueError(f"imresize: scale must be a positive finite number, got {scale!r}")
        shape = (output_size(in_shape[0], float(scale)), output_size(in_shape[1], float(scale)))
        return (float(scale), float(scale)), shape
    assert output_shape is not None
    if len(output_shape) != 2 or any(int(n) != n or n < 1 for n in output_shape):
        raise ValueError(
            f"imresize: output_shape must be two positive integers (H_out, W_out), got {output_shape!r}"
        )
    shape = (int(output_shape[0]), int(output_shape[1]))
    return (shape[0] / in_shape[0], shape[1] / in_shape[1]), shape


def _as_float_image(image: np.ndarray) -> np.ndarray:
    array = np.asarray(image)
    if array.ndim not in (2, 3):
        raise ValueError(f"imresize: expected an (H, W) or (H, W, C) image, got shape {array.shape}")
    if array.shape[0] < 1 or array.shape[1] < 1:
        raise ValueError(f"imresize: empty image of shape {array.shape}")
    if array.dtype == bool or not (
        np.issubdtype(array.dtype, np.integer) or np.issubdtype(array.dtype, np.floating)
    ):
        raise TypeError(f"imresize: expected an integer or float image, got dtype {array.dtype}")
    return array.astype(np.float64, copy=False)


def _kernel(name: str) -> tuple[Kernel, float]:
    try:
        return KERNELS[name]
    except KeyError:
        raise ValueError(f"imresize: unknown kernel {name!r}; expected one of {sorted(KERNELS)}") from None
