"""The fast path of the exact Jaccard index of convex quad pairs (thesis Eq. II.1), issue 16.

:func:`graspsr_lib.grasp.rectangles.jaccard` sends every block of pairs here first. The computation is the
same as the careful one in :mod:`~graspsr_lib.grasp.rectangles` (Green's theorem over the edges of each quad
clipped to the other, Cyrus-Beck intervals), written for speed: corner-major rows ``(5, n)`` whose last row
repeats the first (so "the next corner" is a slice, never a gathered copy), every temporary written into
preallocated buffers, pixel coordinates relative to the first quad's centre (no division by the pair's
scale: the tolerances are scaled instead), and only the pairs that can be settled without any tolerance
decision. A pair is *not* settled here, and is handed back for the careful path, when:

* a quad is not certainly convex (its four turns do not all have the same strict sign), so the careful
  path decides whether to raise;
* a quad is nearly degenerate (area at most :data:`SMALL_AREA` of its longest edge squared);
* a corner lies within :data:`NEAR` (times the pair's longest edge squared) of an edge line of the other
  quad: shared, touching or collinear edges, where the careful path decides explicitly.

Both margins are looser than the careful path's own tolerances (1e-12), so every pair the careful path
would treat specially is handed back, and the settled pairs are well conditioned: the values agree with the
careful path to rounding (at most 5.4e-14 on the benchmark's 200 k pairs; the tests allow 1e-12), and
the rectangle metric recomputes on the careful path any pair within rounding of a judged threshold
(:data:`graspsr_lib.grasp.metric.BORDERLINE`), so its booleans are those of the earlier code.
"""
from __future__ import annotations

import numpy as np

NEAR = 1e-9
"""Hand a pair back when a corner is within ``NEAR * longest_edge**2`` (``|D|``, a distance times an edge
length, px^2) of an edge line of the other quad."""
SMALL_AREA = 1e-9
"""Hand a pair back when a quad's area is at most ``SMALL_AREA * longest_edge**2``."""


def _rows(quads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corner-major x and y rows ``(5, n)`` of quads ``(n, 4, 2)``; row 4 repeats row 0."""
    n = quads.shape[0]
    rows = np.empty((2, 5, n))
    rows[:, :4] = quads.transpose(2, 1, 0)
    rows[:, 4] = rows[:, 0]
    return rows[0], rows[1]


class _Quad:
    """One side of the pairs: the quantities of quads ``(x, y)`` ``(5, n)`` the kernel needs.

    ``ok``: ``(n,)`` the quad is certainly convex and not nearly degenerate; ``longest2`` its longest edge
    squared; ``x, y``: corners relative to ``origin`` ``(5, n)``; ``cross``: ``x_k y_k+1 - y_k x_k+1``
    ``(4, n)``; ``orientation`` the sign of its shoelace area; ``area``; ``ex, ey``: edge vectors times the
    orientation ``(4, n)`` (interior on the left); ``offset`` with ``ex * y - ey * x - offset`` = (distance
    of ``(x, y)`` from edge line ``j``, positive inside) times ``|e_j|``.
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, origin_x: np.ndarray, origin_y: np.ndarray) -> None:
        n = x.shape[1]
        ex, ey = np.empty((5, n)), np.empty((5, n))
        np.subtract(x[1:], x[:4], out=ex[:4])
        np.subtract(y[1:], y[:4], out=ey[:4])
        ex[4], ey[4] = ex[0], ey[0]
        turn = ex[:4] * ey[1:]
        turn -= ey[:4] * ex[1:]
        convex = (turn > 0).all(axis=0)
        convex |= (turn < 0).all(axis=0)
        edge2 = ex[:4] * ex[:4]
        edge2 += ey[:4] * ey[:4]
        self.longest2 = edge2.max(axis=0)
        self.x, self.y = x - origin_x, y - origin_y
        self.cross = self.x[:4] * self.y[1:]
        self.cross -= self.y[:4] * self.x[1:]
        twice_area = self.cross.sum(axis=0)
        self.orientation = np.sign(twice_area)
        self.area = 0.5 * np.abs(twice_area)
        self.ok = convex & (self.area > SMALL_AREA * self.longest2)
        self.ex, self.ey = ex[:4] * self.orientation, ey[:4] * self.orientation
        self.offset = self.ex * self.y[:4]
        self.offset -= self.ey * self.x[:4]


def _clipped_cross(p: _Quad, q: _Quad, cut: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum ``(n,)`` of ``cross(start, end)`` of the pieces of ``p``'s edges inside ``q`` (``p``'s corner
    order), and ``(n,)`` whether a corner of ``p`` is within ``cut`` (``(n,)``, px^2) of an edge line of ``q``.

    ``D[i, j]`` ``(5, 4, n)``: corner ``i`` of ``p`` against edge line ``j`` of ``q`` (row 4 = row 0). The
    piece of edge ``i`` inside half-plane ``j`` starts at ``t = D_ij / (D_ij - D_i+1,j)`` where its start is
    outside and ends ``-D_i+1,j / (D_ij - D_i+1,j)`` before 1 where its end is outside; parallel edges give
    ``0/0`` (ignored by ``fmax``/``fmin``) or ``-x/0`` (empty).
    """
    n = p.x.shape[1]
    distance = np.empty((5, 4, n))
    scratch = np.empty((4, 4, n))
    np.multiply(p.y[:4, None], q.ex[None], out=distance[:4])
    np.multiply(p.x[:4, None], q.ey[None], out=scratch)
    distance[:4] -= scratch
    distance[:4] -= q.offset[None]
    distance[4] = distance[0]
    np.abs(distance[:4], out=scratch)
    near = scratch.min(axis=(0, 1)) <= cut
    below = np.minimum(distance, 0.0)
    step = np.subtract(distance[:4], distance[1:], out=scratch)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo = np.fmax.reduce(below[:4] / step, axis=1)
        np.divide(below[1:], step, out=step)
        t_hi = np.fmin.reduce(step, axis=1)
    np.fmax(t_lo, 0.0, out=t_lo)
    np.fmin(t_hi, 0.0, out=t_hi)
    t_hi += 1.0
    t_hi -= t_lo
    np.maximum(t_hi, 0.0, out=t_hi)
    t_hi *= p.cross
    return t_hi.sum(axis=0), near


def jaccard_settled(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Jaccard index ``(n,)`` of finite quads ``a``, ``b`` ``(n, 4, 2)`` (pixels), and ``(n,)`` whether each
    pair is settled; the index of an unsettled pair is meaningless (recompute it on the careful path)."""
    ax, ay = _rows(a)
    bx, by = _rows(b)
    origin_x, origin_y = ax[:4].mean(axis=0), ay[:4].mean(axis=0)
    first, second = _Quad(ax, ay, origin_x, origin_y), _Quad(bx, by, origin_x, origin_y)
    cut = NEAR * np.maximum(first.longest2, second.longest2)
    from_a, near_a = _clipped_cross(first, second, cut)
    from_b, near_b = _clipped_cross(second, first, cut)
    twice = first.orientation * from_a
    twice += second.orientation * from_b
    intersection = 0.5 * np.maximum(twice, 0.0)
    union = first.area + second.area - intersection
    settled = first.ok & second.ok & ~near_a & ~near_b
    iou = np.divide(intersection, union, out=np.zeros_like(union), where=settled)
    return np.clip(iou, 0.0, 1.0, out=iou), settled
