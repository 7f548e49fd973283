"""Compiled (numba) MATLAB-compatible ``imresize``: the values of :mod:`graspsr_lib.sr.resize`, faster (issue 16
item 5).

:func:`imresize_compiled` and :func:`imresize_uint8_compiled` take the arguments of
:func:`graspsr_lib.sr.resize.imresize` and :func:`~graspsr_lib.sr.resize.imresize_uint8` and return the same
arrays bit for bit. They use the same sparse weight matrix per dimension
(:func:`graspsr_lib.sr.resize.weight_matrix`, its stored zeros dropped exactly where ``resize`` drops them)
and add, for each output value, ``weight * input`` onto ``+0.0`` in the matrix's stored order, which is what
scipy's CSR product does; compiled without ``fastmath``, so no product and sum are fused or reordered.
What changes is the work around the products: a uint8 image is read as it is (no float64 copy; the
column pass moves its pixels, as ``resize`` does, as 3-byte items), the product is one compiled loop instead
of scipy's, and the uint8 route rounds inside the pass. Output rows are
spread over numba's threads (``numba.prange``); every value is computed by the same scalar code on
whichever thread, so the result does not depend on the thread count.

``graspsr_lib.sr.resize`` keeps its scipy products until the next regeneration of the cached SR modules
(changing it now would mark every cached module and the 01/04/05/07 results stale; docs/protocols.md,
"MATLAB bicubic"). ``benchmarks/bench_matlab_bicubic.py`` times both and checks them equal.
"""
from __future__ import annotations

import numpy as np

from graspsr_lib.common.compiled import EXACT_PARALLEL, numba
from graspsr_lib.sr.resize import (
    _as_float_image,
    _axis_first_2d,
    _dimension_order,
    _scales_and_shape,
    weight_matrix,
)


@numba.njit(**EXACT_PARALLEL)
def _pass(signal: np.ndarray, data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, out: np.ndarray,
          rounded: np.ndarray, channels: int, to_uint8: bool, transposed: bool) -> None:
    """Resize ``signal`` ``(L, W * C)`` (any real dtype) along its first axis: value ``(i, w, c)`` is
    ``sum_k data[k] * signal[indices[k], w * C + c]`` over row ``i``'s entries ``k`` in order, from +0.0.
    Written to ``out`` float64 ``(L_out, W, C)``, or ``(W, L_out, C)`` when ``transposed`` (the layout the
    next pass along the other axis reads), ``C = channels``; with ``to_uint8`` to ``rounded`` (uint8, the
    same shape) instead: the value clipped to [0, 255], plus 0.5, floored."""
    width = signal.shape[1]
    for i in numba.prange(indptr.shape[0] - 1):
        row = np.zeros(width)
        for k in range(indptr[i], indptr[i + 1]):
            weight = data[k]
            source = indices[k]
            for v in range(width):
                row[v] += weight * signal[source, v]
        for w in range(width // channels):
            for c in range(channels):
                value = row[w * channels + c]
                if to_uint8:
                    byte = np.uint8(np.floor(min(max(value, 0.0), 255.0) + 0.5))
                    if transposed:
                        rounded[w, i, c] = byte
                    else:
                        rounded[i, w, c] = byte
                elif transposed:
                    out[w, i, c] = value
                else:
                    out[i, w, c] = value


def _matrix(in_length: int, out_length: int, scale: float, kernel: str, antialiasing: bool,
            drop_zeros: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(data, indices, indptr)`` of :func:`graspsr_lib.sr.resize.weight_matrix`, its stored zeros dropped
    when ``drop_zeros`` (as ``resize`` drops them: only where every value is finite)."""
    matrix = weight_matrix(in_length, out_length, scale, kernel, antialiasing)
    if drop_zeros:
        matrix.eliminate_zeros()
    return (np.ascontiguousarray(matrix.data, dtype=np.float64), np.ascontiguousarray(matrix.indices, dtype=np.int64),
            np.ascontiguousarray(matrix.indptr, dtype=np.int64))


def _passes(image: np.ndarray, scales: tuple[float, float], out_shape: tuple[int, int], kernel: str,
            antialiasing: bool, *, finite: bool, to_uint8: bool) -> np.ndarray:
    """Both passes in MATLAB's order on ``image`` ``(H, W, C)``; returns ``(H_out, W_out, C)`` (float64, or
    uint8 rounded after each pass). A pass reads the image with its axis first (rows: ``(H, W, C)``, columns:
    the pixel-transposed ``(W, H, C)``); the first pass writes its result in the layout the second reads, so
    only a first pass along columns needs a transposed copy of the input, as in ``resize``."""
    order = _dimension_order(scales)
    current, transposed = image, False  # transposed: `current` holds (W, H, C)
    if order[0] == 1:
        current, transposed = _axis_first_2d(image, 1).reshape(image.shape[1], image.shape[0], image.shape[2]), True
    for step, axis in enumerate(order):
        length, other, channels = current.shape
        signal = current.reshape(length, other * channels)
        drop = finite or bool(np.isfinite(signal).all())
        data, indices, indptr = _matrix(length, out_shape[axis], scales[axis], kernel, antialiasing, drop)
        swap = step < len(order) - 1  # write the layout the next pass (the other axis) reads
        shape = (other, out_shape[axis], channels) if swap else (out_shape[axis], other, channels)
        out = np.empty(shape if not to_uint8 else (0, 0, 0))
        rounded = np.empty(shape if to_uint8 else (0, 0, 0), np.uint8)
        _pass(signal, data, indices, indptr, out, rounded, channels, to_uint8, swap)
        current, transposed = (rounded if to_uint8 else out), transposed != swap
    return current.transpose(1, 0, 2) if transposed else current


def imresize_compiled(image: np.ndarray, scale: float | None = None, output_shape: tuple[int, int] | None = None,
                      *, kernel: str = "cubic", antialiasing: bool = True) -> np.ndarray:
    """:func:`graspsr_lib.sr.resize.imresize` compiled: ``(H, W)`` or ``(H, W, C)`` -> float64 in the
    input's units, unrounded, the same bits. Give exactly one of ``scale`` or ``output_shape``."""
    array = _as_float_image(image)  # the checks and messages of imresize
    source = np.asarray(image)
    finite = np.issubdtype(source.dtype, np.integer)  # and so stays finite through both passes
    scales, out_shape = _scales_and_shape(array.shape[:2], scale, output_shape)
    pixels = source if finite else array  # integer pixels are read as they are (exact in float64)
    three = np.ascontiguousarray(pixels).reshape(pixels.shape[0], pixels.shape[1], -1)
    result = _passes(three, scales, out_shape, kernel, antialiasing, finite=finite, to_uint8=False)
    return result.reshape(out_shape + pixels.shape[2:])


def imresize_uint8_compiled(image: np.ndarray, scale: float | None = None,
                            output_shape: tuple[int, int] | None = None, *, kernel: str = "cubic",
                            antialiasing: bool = True) -> np.ndarray:
    """:func:`graspsr_lib.sr.resize.imresize_uint8` compiled: uint8 in, uint8 out, rounded after each pass
    (half away from zero, clipped), the same bytes."""
    array = np.asarray(image)
    if array.dtype != np.uint8:
        raise TypeError(f"imresize_uint8: expected a uint8 image, got dtype {array.dtype}")
    _as_float_image(array)  # the shape checks
    scales, out_shape = _scales_and_shape(array.shape[:2], scale, output_shape)
    three = np.ascontiguousarray(array).reshape(array.shape[0], array.shape[1], -1)
    result = _passes(three, scales, out_shape, kernel, antialiasing, finite=True, to_uint8=True)
    return result.reshape(out_shape + array.shape[2:])
