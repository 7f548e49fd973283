"""Compiled (numba) fast path of the exact Jaccard index of convex quad pairs and of the rectangle metric's
pair loop, issue 16 item 5.

The arithmetic is that of :func:`graspsr_lib.grasp.overlap.jaccard_settled`, operation for operation and in
the same order (Green's theorem over the edges of each quad clipped to the other, Cyrus-Beck intervals,
coordinates relative to the first quad's centre), written as one scalar loop over pairs instead of numpy
passes over ``(5, n)`` rows: no temporaries, every pair read once. It is compiled without ``fastmath`` and
with numpy's floating-point error model (``x / 0`` is ``inf`` or ``nan`` as in numpy, not an exception), so
the settled values are those of the numpy fast path (bit for bit on the tests' and the benchmark's mixes).
A pair is *not* settled, exactly as there, when a quad is not certainly convex, nearly degenerate
(:data:`~graspsr_lib.grasp.overlap.SMALL_AREA`) or a corner lies within
:data:`~graspsr_lib.grasp.overlap.NEAR` of an edge line of the other quad; callers send those pairs to
:func:`graspsr_lib.grasp.rectangles.jaccard_careful`.

The pair loops (:func:`jaccard_pairs`, :func:`metric_pairs`) spread their pairs over numba's threads
(:data:`graspsr_lib.common.compiled.EXACT_PARALLEL`); each pair is held in scalars and 4-tuples (registers).

Public: :func:`jaccard_compiled` (the same values as :func:`graspsr_lib.grasp.rectangles.jaccard`).
The rectangle metric on per-image lists is in :mod:`graspsr_lib.grasp.metric_compiled`.
"""
from __future__ import annotations

import math

import numpy as np

from graspsr_lib.common.compiled import EXACT, EXACT_PARALLEL, numba
from graspsr_lib.grasp.overlap import NEAR, SMALL_AREA
from graspsr_lib.grasp.rectangles import _as_corners, jaccard_careful  # rectangles.jaccard's checks and messages

UNSETTLED = 1
"""Flag of :func:`metric_pairs`: the pair needs the careful path (non-convex, near-degenerate or touching)."""
ANGLE_BORDERLINE = 2
"""Flag of :func:`metric_pairs`: the angle difference is within :data:`ANGLE_MARGIN` of the threshold."""
JACCARD_BORDERLINE = 4
"""Flag of :func:`metric_pairs`: the Jaccard index is within the borderline margin of a judged threshold."""
ANGLE_MARGIN = 1e-12
"""Radians. ``atan2`` here (the C library's) and numpy's (SIMD) may differ by a few units in the last
place (about 1e-15 rad), so an angle difference this close to the threshold is decided again with numpy's
own functions (:func:`graspsr_lib.grasp.rectangles.opening_angle`)."""

@numba.njit(**EXACT)
def _side(x0: float, x1: float, x2: float, x3: float, y0: float, y1: float, y2: float, y3: float,
          origin_x: float, origin_y: float) -> tuple:
    """One quad of a pair (corners ``(x_k, y_k)`` px), as ``overlap._Quad``: (certainly convex and not
    nearly degenerate, longest edge squared px^2, orientation -1/0/+1, area px^2, then 4-tuples: corners x
    and y relative to the origin, ``x_k y_k+1 - y_k x_k+1``, edge vectors ex and ey times the orientation
    (interior on the left), edge-line offsets px^2)."""
    ex0, ex1, ex2, ex3 = x1 - x0, x2 - x1, x3 - x2, x0 - x3
    ey0, ey1, ey2, ey3 = y1 - y0, y2 - y1, y3 - y2, y0 - y3
    t0 = ex0 * ey1 - ey0 * ex1
    t1 = ex1 * ey2 - ey1 * ex2
    t2 = ex2 * ey3 - ey2 * ex3
    t3 = ex3 * ey0 - ey3 * ex0
    convex = ((t0 > 0) & (t1 > 0) & (t2 > 0) & (t3 > 0)) | ((t0 < 0) & (t1 < 0) & (t2 < 0) & (t3 < 0))
    longest2 = ex0 * ex0 + ey0 * ey0
    edge2 = ex1 * ex1 + ey1 * ey1
    longest2 = edge2 if edge2 > longest2 else longest2
    edge2 = ex2 * ex2 + ey2 * ey2
    longest2 = edge2 if edge2 > longest2 else longest2
    edge2 = ex3 * ex3 + ey3 * ey3
    longest2 = edge2 if edge2 > longest2 else longest2
    x0, x1, x2, x3 = x0 - origin_x, x1 - origin_x, x2 - origin_x, x3 - origin_x
    y0, y1, y2, y3 = y0 - origin_y, y1 - origin_y, y2 - origin_y, y3 - origin_y
    c0 = x0 * y1 - y0 * x1
    c1 = x1 * y2 - y1 * x2
    c2 = x2 * y3 - y2 * x3
    c3 = x3 * y0 - y3 * x0
    twice_area = ((c0 + c1) + c2) + c3
    o = 1.0 if twice_area > 0 else (-1.0 if twice_area < 0 else 0.0)
    area = 0.5 * abs(twice_area)
    ex0, ex1, ex2, ex3 = ex0 * o, ex1 * o, ex2 * o, ex3 * o
    ey0, ey1, ey2, ey3 = ey0 * o, ey1 * o, ey2 * o, ey3 * o
    offset = (ex0 * y0 - ey0 * x0, ex1 * y1 - ey1 * x1, ex2 * y2 - ey2 * x2, ex3 * y3 - ey3 * x3)
    ok = convex & (area > SMALL_AREA * longest2)
    return (ok, longest2, o, area, (x0, x1, x2, x3), (y0, y1, y2, y3), (c0, c1, c2, c3),
            (ex0, ex1, ex2, ex3), (ey0, ey1, ey2, ey3), offset)


@numba.njit(**EXACT)
def _distances(x: float, y: float, ex: tuple, ey: tuple, offset: tuple) -> tuple:
    """``D_j`` of point ``(x, y)`` for the 4 edge lines ``j`` of a quad (4-tuples of :func:`_side`): its
    distance from the line (positive inside) times the edge length, px^2."""
    return ((y * ex[0] - x * ey[0]) - offset[0], (y * ex[1] - x * ey[1]) - offset[1],
            (y * ex[2] - x * ey[2]) - offset[2], (y * ex[3] - x * ey[3]) - offset[3])


@numba.njit(**EXACT)
def _smallest(d: tuple, nearest: float) -> float:
    """The smallest of ``nearest`` and the ``|d_j|`` of a 4-tuple."""
    for j in range(4):
        magnitude = abs(d[j])
        nearest = magnitude if magnitude < nearest else nearest
    return nearest


@numba.njit(**EXACT)
def _term(start: float, end: float, t_lo: float, t_hi: float) -> tuple[float, float]:
    """One half-plane of the Cyrus-Beck interval of an edge whose ends have ``D`` ``start`` and ``end``:
    ``t_lo`` raised to ``min(start, 0) / step`` and ``t_hi`` (``-(1 - t)``) lowered to ``min(end, 0) /
    step``, ``step = start - end``. Starting both from 0, this is numpy's ``fmax``/``fmin`` reduction and
    then ``fmax(t_lo, 0)``/``fmin(t_hi, 0)``: a NaN term (``0 / 0``, a parallel edge) fails the comparison
    and is ignored; selects, no branch."""
    step = start - end
    lo = (start if start <= 0.0 else 0.0) / step
    hi = (end if end <= 0.0 else 0.0) / step
    return (lo if lo > t_lo else t_lo), (hi if hi < t_hi else t_hi)


@numba.njit(**EXACT)
def _piece(start: tuple, end: tuple, cross: float) -> float:
    """``cross(start, end)`` of the piece of an edge inside the other quad, ``max((t_hi + 1) - t_lo, 0)``
    times the edge's ``cross``; ``start``, ``end``: ``D`` of its ends for the 4 edge lines (4-tuples)."""
    t_lo, t_hi = _term(start[0], end[0], 0.0, 0.0)
    t_lo, t_hi = _term(start[1], end[1], t_lo, t_hi)
    t_lo, t_hi = _term(start[2], end[2], t_lo, t_hi)
    t_lo, t_hi = _term(start[3], end[3], t_lo, t_hi)
    piece = (t_hi + 1.0) - t_lo
    piece = piece if (piece >= 0.0 or piece != piece) else 0.0  # np.maximum keeps a NaN
    return piece * cross


@numba.njit(**EXACT)
def _clip(px: tuple, py: tuple, pc: tuple, qex: tuple, qey: tuple, qoff: tuple, cut: float) -> tuple[float, bool]:
    """Sum of ``cross(start, end)`` of the pieces of quad ``p``'s edges inside quad ``q`` (4-tuples of
    :func:`_side`) in ``p``'s corner order, and whether a corner of ``p`` lies within ``cut`` (px^2) of an
    edge line of ``q``, as ``overlap._clipped_cross``."""
    d0 = _distances(px[0], py[0], qex, qey, qoff)
    d1 = _distances(px[1], py[1], qex, qey, qoff)
    d2 = _distances(px[2], py[2], qex, qey, qoff)
    d3 = _distances(px[3], py[3], qex, qey, qoff)
    nearest = _smallest(d3, _smallest(d2, _smallest(d1, _smallest(d0, math.inf))))
    total = ((_piece(d0, d1, pc[0]) + _piece(d1, d2, pc[1])) + _piece(d2, d3, pc[2])) + _piece(d3, d0, pc[3])
    return total, nearest <= cut


@numba.njit(**EXACT)
def _pair(ax0: float, ax1: float, ax2: float, ax3: float, ay0: float, ay1: float, ay2: float, ay3: float,
          bx0: float, bx1: float, bx2: float, bx3: float, by0: float, by1: float, by2: float,
          by3: float) -> tuple[float, bool]:
    """Jaccard index of quads ``a``, ``b`` (corners ``(ax_k, ay_k)``, ``(bx_k, by_k)`` px) and whether the
    pair is settled, as ``overlap.jaccard_settled`` (the index of an unsettled pair is 0 and meaningless)."""
    origin_x = (((ax0 + ax1) + ax2) + ax3) / 4.0  # numpy's mean over the 4 corners
    origin_y = (((ay0 + ay1) + ay2) + ay3) / 4.0
    ok_a, longest2_a, orientation_a, area_a, ax, ay, ac, aex, aey, aoff = _side(
        ax0, ax1, ax2, ax3, ay0, ay1, ay2, ay3, origin_x, origin_y)
    ok_b, longest2_b, orientation_b, area_b, bx, by, bc, bex, bey, boff = _side(
        bx0, bx1, bx2, bx3, by0, by1, by2, by3, origin_x, origin_y)
    cut = NEAR * (longest2_a if longest2_a >= longest2_b else longest2_b)
    from_a, near_a = _clip(ax, ay, ac, bex, bey, boff, cut)
    from_b, near_b = _clip(bx, by, bc, aex, aey, aoff, cut)
    twice = orientation_a * from_a + orientation_b * from_b
    intersection = 0.5 * (twice if (twice >= 0.0 or twice != twice) else 0.0)
    union = (area_a + area_b) - intersection
    settled = ok_a & ok_b & (not near_a) & (not near_b)
    iou = intersection / union
    iou = iou if (iou >= 0.0 or iou != iou) else 0.0  # np.clip(iou, 0, 1)
    iou = iou if (iou <= 1.0 or iou != iou) else 1.0
    return (iou if settled else 0.0), settled


@numba.njit(**EXACT_PARALLEL)
def jaccard_pairs(a: np.ndarray, b: np.ndarray, out: np.ndarray, settled: np.ndarray) -> int:
    """Jaccard index ``out`` ``(n,)`` of finite quads ``a[m]``, ``b[m]`` (``(n, 4, 2)`` px, float64) and
    ``settled`` ``(n,)``; returns the number of unsettled pairs (their ``out`` is 0: recompute them)."""
    unsettled = 0
    for m in numba.prange(a.shape[0]):
        out[m], settled[m] = _pair(a[m, 0, 0], a[m, 1, 0], a[m, 2, 0], a[m, 3, 0],
                                   a[m, 0, 1], a[m, 1, 1], a[m, 2, 1], a[m, 3, 1],
                                   b[m, 0, 0], b[m, 1, 0], b[m, 2, 0], b[m, 3, 0],
                                   b[m, 0, 1], b[m, 1, 1], b[m, 2, 1], b[m, 3, 1])
        unsettled += not settled[m]
    return unsettled


@numba.njit(**EXACT)
def _opening_angle(quads: np.ndarray, index: int) -> float:
    """``rectangles.opening_angle`` of ``quads[index]`` ``(4, 2)``: radians in ``[0, pi)``."""
    dx = (quads[index, 1, 0] - quads[index, 0, 0]) + (quads[index, 2, 0] - quads[index, 3, 0])
    dy = (quads[index, 1, 1] - quads[index, 0, 1]) + (quads[index, 2, 1] - quads[index, 3, 1])
    theta = math.atan2(-dy, dx)
    if theta < 0:
        theta = theta + math.pi
    if theta >= math.pi:
        theta = theta - math.pi
    return theta


@numba.njit(**EXACT_PARALLEL)
def metric_pairs(predictions: np.ndarray, truths: np.ndarray, offsets: np.ndarray, angle_threshold: float,
                 thresholds: np.ndarray, borderline: float, scores: np.ndarray, flags: np.ndarray) -> int:
    """The rectangle metric's pair loop: prediction ``i`` (``(N, 4, 2)`` px) against its ground truths
    ``truths[offsets[i]:offsets[i + 1]]`` (``(M, 4, 2)`` px, ``offsets`` ``(N + 1,)``).

    ``scores`` ``(M,)``: the Jaccard index of each pair whose opening angles differ (mod pi) by less than
    ``angle_threshold`` (radians), else 0; ``flags`` ``(M,)`` uint8: :data:`UNSETTLED`,
    :data:`ANGLE_BORDERLINE` (within :data:`ANGLE_MARGIN` of ``angle_threshold``: the geometry is computed
    anyway) and :data:`JACCARD_BORDERLINE` (within ``borderline`` of one of ``thresholds``). Returns the
    number of flagged pairs, which the caller decides again with numpy's functions and the careful path.
    """
    flagged = 0
    for i in numba.prange(predictions.shape[0]):
        predicted_angle = _opening_angle(predictions, i)
        for k in range(offsets[i], offsets[i + 1]):
            difference = predicted_angle - _opening_angle(truths, k)  # rectangles.opening_angle_difference
            if difference < 0:
                difference = difference + math.pi
            if difference >= math.pi:
                difference = difference - math.pi
            difference = min(difference, math.pi - difference)
            flag = ANGLE_BORDERLINE if abs(difference - angle_threshold) <= ANGLE_MARGIN else 0
            score = 0.0
            if difference < angle_threshold or flag:
                score, settled = _pair(
                    predictions[i, 0, 0], predictions[i, 1, 0], predictions[i, 2, 0], predictions[i, 3, 0],
                    predictions[i, 0, 1], predictions[i, 1, 1], predictions[i, 2, 1], predictions[i, 3, 1],
                    truths[k, 0, 0], truths[k, 1, 0], truths[k, 2, 0], truths[k, 3, 0],
                    truths[k, 0, 1], truths[k, 1, 1], truths[k, 2, 1], truths[k, 3, 1])
                if not settled:
                    flag |= UNSETTLED
                for threshold in thresholds:
                    if abs(score - threshold) <= borderline:
                        flag |= JACCARD_BORDERLINE
                if not difference < angle_threshold:
                    score = 0.0
            scores[k] = score
            flags[k] = flag
            flagged += flag != 0
    return flagged


def non_convex(quads: np.ndarray) -> np.ndarray:
    """``(n,)`` whether quads ``(n, 4, 2)`` turn both ways by more than 1e-9 of the product of the edge
    lengths (the careful path's test: such a quad raises there; zero-area quads pass)."""
    edges = np.roll(quads, -1, axis=1) - quads
    squared = (edges * edges).sum(axis=-1)
    following = np.roll(edges, -1, axis=1)
    turn = edges[..., 0] * following[..., 1] - edges[..., 1] * following[..., 0]
    slack = 1e-9 * np.sqrt(squared * np.roll(squared, -1, axis=1))
    return (turn > slack).any(axis=1) & (turn < -slack).any(axis=1)


def jaccard_compiled(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact Jaccard index of pairs of convex quads: :func:`graspsr_lib.grasp.rectangles.jaccard` compiled.

    Args:
        a: corners ``(N, 4, 2)`` in pixels; any leading shape that broadcasts against ``b`` works.
        b: corners ``(N, 4, 2)``.

    Returns:
        ``(N,)`` (the broadcast leading shape) Jaccard index in ``[0, 1]``: the settled pairs from the
        compiled kernel (the numpy fast path's values), the others (touching, collinear, near-degenerate)
        from :func:`~graspsr_lib.grasp.rectangles.jaccard_careful`. A non-convex quad raises
        ``ValueError`` naming ``a`` or ``b`` and the pair, as :func:`~graspsr_lib.grasp.rectangles.jaccard`.
    """
    first, second = _as_corners(a, "a"), _as_corners(b, "b")
    try:
        leading = np.broadcast_shapes(first.shape[:-2], second.shape[:-2])
    except ValueError:
        raise ValueError(
            f"a and b: expected corners (N, 4, 2) of the same N (or broadcastable leading shapes), "
            f"got {first.shape} and {second.shape}"
        ) from None
    first = np.ascontiguousarray(np.broadcast_to(first, leading + (4, 2)).reshape(-1, 4, 2))
    second = np.ascontiguousarray(np.broadcast_to(second, leading + (4, 2)).reshape(-1, 4, 2))
    result = np.empty(first.shape[0])
    settled = np.empty(first.shape[0], dtype=np.bool_)
    if jaccard_pairs(first, second, result, settled):
        redo = np.flatnonzero(~settled)
        for name, quads in (("a", first), ("b", second)):
            bad = non_convex(quads[redo])
            if bad.any():
                pair = int(redo[np.argmax(bad)])
                where = tuple(int(i) for i in np.unravel_index(pair, leading))
                raise ValueError(
                    f"{name}: the quad of pair {where} is not convex: {quads[pair].tolist()}; expected the 4 "
                    "corners in order round the rectangle (either direction)"
                )
        result[redo] = jaccard_careful(first[redo], second[redo])
    return result.reshape(leading)
