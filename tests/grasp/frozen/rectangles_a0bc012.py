# FROZEN COPY of graspsr_lib/grasp/rectangles.py at commit a0bc012 (issue 16, before the fast overlap path), the
# reference of tests/grasp/test_metric_reference.py: do not edit.
"""Grasp rectangles: corner and grasp-vector forms, angles, and the exact Jaccard index (thesis Eq. II.1).

Conventions (image coordinates, pixels: x to the right, y down, origin at the top-left pixel):

* **Corners** ``(..., 4, 2)``, ``(x, y)`` per corner in the order of the Cornell rectangle files.
  The edge ``p0 -> p1`` is the jaw-closing direction (the gripper opening, ``w``); ``p1 -> p2`` runs
  along a gripper plate (``h``). Corners may go round the rectangle in either direction.
* **Grasp vector** ``(..., 5)``: ``[x, y, theta, w, h]``: centre, opening angle, opening width and plate
  length. ``theta`` is the angle of the opening edge measured anticlockwise *as displayed*
  (``atan2(-(y1 - y0), x1 - x0)``: the image y axis is flipped), wrapped into ``[0, pi)`` because a
  parallel-jaw grasp is symmetric under a half turn.
"""
from __future__ import annotations

import numpy as np

_DEGENERATE_AREA = 1e-12
"""A quad whose area is below this fraction of its squared longest edge counts as zero-area."""
_TOLERANCE = 1e-12
"""Slack, relative to the longest edge of a pair, of the inside and on-segment tests in :func:`jaccard`."""
_CHUNK = 4096
"""Pairs per vectorised block in :func:`jaccard` (bounds the temporary memory)."""
_NEXT = np.array([1, 2, 3, 0])
"""Index of the next corner round a quad."""


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """z-component of the cross product of 2-vectors ``(..., 2)``."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _as_float_array(values: np.ndarray, name: str, tail: tuple[int, ...], expected: str) -> np.ndarray:
    """``values`` as finite float64 with trailing shape ``tail``; ``ValueError`` naming ``name`` otherwise."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim < len(tail) or array.shape[array.ndim - len(tail):] != tail:
        raise ValueError(f"{name}: expected shape {expected}, got {array.shape}")
    if not np.isfinite(array).all():
        bad = np.argwhere(~np.isfinite(array))[0]
        raise ValueError(
            f"{name}: expected finite values, got {array[tuple(bad)]} at index {tuple(int(i) for i in bad)}"
        )
    return array


def _as_corners(corners: np.ndarray, name: str) -> np.ndarray:
    return _as_float_array(corners, name, (4, 2), "(..., 4, 2) corners [x, y] in pixels")


def _as_grasps(grasps: np.ndarray, name: str) -> np.ndarray:
    array = _as_float_array(grasps, name, (5,), "(..., 5) grasps [x, y, theta, w, h]")
    negative = (array[..., 3] < 0) | (array[..., 4] < 0)
    if negative.any():
        index = tuple(int(i) for i in np.argwhere(negative)[0])
        raise ValueError(f"{name}: expected opening w >= 0 and plate length h >= 0, got {array[index]} at {index}")
    return array


def wrap_angle(theta: np.ndarray, period: float = np.pi) -> np.ndarray:
    """Angles (radians, any shape) wrapped into ``[0, period)``.

    Unlike a bare ``np.mod``, a tiny negative angle maps to 0, never to ``period`` itself.
    """
    if not period > 0:
        raise ValueError(f"period: expected a positive number of radians, got {period}")
    wrapped = np.mod(np.asarray(theta, dtype=np.float64), period)
    return np.where(wrapped >= period, wrapped - period, wrapped)


def angle_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unsigned difference of grasp angles (radians, broadcast) modulo ``pi``, in ``[0, pi/2]``.

    Angles ``0`` and ``pi`` are the same parallel-jaw grasp, so ``angle_difference(0.01, pi - 0.01)`` is 0.02.
    """
    difference = wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))
    return np.minimum(difference, np.pi - difference)


def polygon_area(corners: np.ndarray) -> np.ndarray:
    """Absolute (shoelace) area of polygons ``(..., K, 2)`` given in vertex order, in squared pixels ``(...)``."""
    vertices = np.asarray(corners, dtype=np.float64)
    if vertices.ndim < 2 or vertices.shape[-1] != 2 or vertices.shape[-2] < 3:
        raise ValueError(f"corners: expected shape (..., K, 2) with K >= 3 vertices, got {vertices.shape}")
    centred = vertices - vertices.mean(axis=-2, keepdims=True)
    return 0.5 * np.abs(_cross(centred, np.roll(centred, -1, axis=-2)).sum(axis=-1))


def corners_to_grasp(corners: np.ndarray) -> np.ndarray:
    """Grasp vectors ``(..., 5)`` ``[x, y, theta, w, h]`` of rectangles given by corners ``(..., 4, 2)``.

    The centre is the mean of the corners. Opposite edges are averaged so that listing the corners in
    reverse order (or starting from ``p2``) gives the same grasp: ``w`` is the mean length of
    ``p0 -> p1`` and ``p3 -> p2``, ``h`` that of ``p1 -> p2`` and ``p0 -> p3``, and ``theta`` the angle of
    ``(p1 - p0) + (p2 - p3)``. For a parallelogram (the Cornell labels are rectangles to 1e-3 px) these
    are exactly the length and angle of the opening edge ``p0 -> p1`` and the length of ``p1 -> p2``.
    """
    quads = _as_corners(corners, "corners")
    p0, p1, p2, p3 = (quads[..., i, :] for i in range(4))
    theta = _opening_angle(quads)
    w = 0.5 * (np.linalg.norm(p1 - p0, axis=-1) + np.linalg.norm(p2 - p3, axis=-1))
    h = 0.5 * (np.linalg.norm(p2 - p1, axis=-1) + np.linalg.norm(p3 - p0, axis=-1))
    centre = quads.mean(axis=-2)
    return np.stack([centre[..., 0], centre[..., 1], theta, w, h], axis=-1)


def opening_angle(corners: np.ndarray) -> np.ndarray:
    """Grasp angle ``theta`` ``(...)`` in ``[0, pi)`` of rectangles ``(..., 4, 2)``, as in :func:`corners_to_grasp`."""
    return _opening_angle(_as_corners(corners, "corners"))


def _opening_angle(quads: np.ndarray) -> np.ndarray:
    """Angle of ``(p1 - p0) + (p2 - p3)``, anticlockwise as displayed, wrapped into ``[0, pi)``."""
    x, y = quads[..., 0], quads[..., 1]
    dx = (x[..., 1] - x[..., 0]) + (x[..., 2] - x[..., 3])
    dy = (y[..., 1] - y[..., 0]) + (y[..., 2] - y[..., 3])
    return wrap_angle(np.arctan2(-dy, dx))


def grasp_to_corners(grasps: np.ndarray) -> np.ndarray:
    """Corners ``(..., 4, 2)`` of grasp vectors ``(..., 5)`` ``[x, y, theta, w, h]``.

    ``p0 -> p1`` is the opening (length ``w``, at angle ``theta`` anticlockwise as displayed) and
    ``p1 -> p2`` a plate (length ``h``). For ``theta = 0`` the corners are top-left, top-right,
    bottom-right, bottom-left as displayed. ``theta`` may be any angle; sizes must be non-negative.
    """
    vectors = _as_grasps(grasps, "grasps")
    x, y, theta, w, h = (vectors[..., i] for i in range(5))
    # Unit vector of the opening in image coordinates (y down) and the plate direction, 90 deg clockwise
    # as displayed from it.
    opening = np.stack([np.cos(theta), -np.sin(theta)], axis=-1)
    plate = np.stack([np.sin(theta), np.cos(theta)], axis=-1)
    half_opening = 0.5 * w[..., None] * opening
    half_plate = 0.5 * h[..., None] * plate
    centre = np.stack([x, y], axis=-1)
    return np.stack(
        [
            centre - half_opening - half_plate,
            centre + half_opening - half_plate,
            centre + half_opening + half_plate,
            centre - half_opening + half_plate,
        ],
        axis=-2,
    )


def jaccard(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact Jaccard index (intersection over union, thesis Eq. II.1) of pairs of convex quadrilaterals.

    Args:
        a: corners ``(N, 4, 2)`` in pixels; any leading shape that broadcasts against ``b`` works.
        b: corners ``(N, 4, 2)``.

    Returns:
        ``(N,)`` Jaccard index in ``[0, 1]``.

    The intersection area is computed exactly (up to float rounding), without rasterisation, by Green's
    theorem: each edge of one quad is clipped to the other quad (Cyrus-Beck: an interval of the edge per
    half-plane, no polygon is built or sorted), and the pieces inside sum to the area (it agrees with
    shapely's polygon overlay to 1e-9 and with this function's earlier vertex-sorting form to 1e-12).
    Pairs where a corner lies within the tolerance of the other quad's edge lines (shared or touching
    edges) are recomputed with collinear edges decided explicitly. Corners may run either way round and
    start at any corner. Rectangles that
    only share an edge or a corner give 0 (to rounding). A zero-area (degenerate) quad, e.g. a grasp with ``w = 0``, has
    Jaccard 0 with every quad, also with another degenerate one (a zero-area union defines 0).
    Non-convex or self-intersecting quads (corners out of order) and non-finite corners raise
    ``ValueError``.
    """
    first = _as_corners(a, "a")
    second = _as_corners(b, "b")
    try:
        leading = np.broadcast_shapes(first.shape[:-2], second.shape[:-2])
    except ValueError:
        raise ValueError(
            f"a and b: expected corners (N, 4, 2) of the same N (or broadcastable leading shapes), "
            f"got {first.shape} and {second.shape}"
        ) from None
    first = np.broadcast_to(first, leading + (4, 2)).reshape(-1, 4, 2)
    second = np.broadcast_to(second, leading + (4, 2)).reshape(-1, 4, 2)
    result = np.empty(first.shape[0])
    for start in range(0, first.shape[0], _CHUNK):
        stop = start + _CHUNK
        result[start:stop] = _jaccard_block(first[start:stop], second[start:stop], start, leading)
    return result.reshape(leading)


def _jaccard_block(a: np.ndarray, b: np.ndarray, start: int, leading: tuple[int, ...]) -> np.ndarray:
    """Jaccard index ``(n,)`` of finite quads ``a``, ``b`` ``(n, 4, 2)``, pairs ``start`` on of ``leading``.

    Coordinates are held corner-major, ``(4, n)`` per axis, so every reduction over corners is an
    elementwise operation on rows.
    """
    ax, ay = np.ascontiguousarray(a[:, :, 0].T), np.ascontiguousarray(a[:, :, 1].T)
    bx, by = np.ascontiguousarray(b[:, :, 0].T), np.ascontiguousarray(b[:, :, 1].T)
    longest = []
    for name, x, y in (("a", ax, ay), ("b", bx, by)):
        squared = _squared_edges(x, y)
        bad = _non_convex(x, y, squared)
        if bad.any():
            first_bad = int(np.argmax(bad))
            index = tuple(int(i) for i in np.unravel_index(start + first_bad, leading))
            corners = np.stack([x[:, first_bad], y[:, first_bad]], axis=-1).tolist()
            raise ValueError(
                f"{name}: the quad of pair {index} is not convex: {corners}; expected the 4 corners in "
                "order round the rectangle (either direction)"
            )
        longest.append(np.sqrt(squared.max(axis=0)))
    # Work relative to a's centre in units of the pair's longest edge: the tolerances become relative.
    longest_a, longest_b = longest
    scale = np.maximum(longest_a, longest_b)
    scale = np.where(scale > 0, scale, 1.0)
    origin_x, origin_y = ax.mean(axis=0), ay.mean(axis=0)
    ax, ay = (ax - origin_x) / scale, (ay - origin_y) / scale
    bx, by = (bx - origin_x) / scale, (by - origin_y) / scale

    signed_a = 0.5 * (ax * ay[_NEXT] - ax[_NEXT] * ay).sum(axis=0)
    signed_b = 0.5 * (bx * by[_NEXT] - bx[_NEXT] * by).sum(axis=0)
    area_a, area_b = np.abs(signed_a), np.abs(signed_b)
    degenerate = (area_a <= _DEGENERATE_AREA * (longest_a / scale) ** 2) | (
        area_b <= _DEGENERATE_AREA * (longest_b / scale) ** 2
    )

    # Green's theorem: twice the intersection area is the sum of cross(start, end) over the pieces of
    # a's edges inside b and of b's edges inside a, each quad's pieces taken counter-clockwise.
    orient_a, orient_b = np.sign(signed_a), np.sign(signed_b)
    twice, near_a = _clipped_edges_cross(ax, ay, bx, by, orient_b)
    twice *= orient_a
    from_b, near_b = _clipped_edges_cross(bx, by, ax, ay, orient_a)
    twice += orient_b * from_b
    careful = np.flatnonzero(near_a | near_b)
    if careful.size:  # a corner within the tolerance of the other quad's edge lines: edges may be collinear
        twice[careful] = _twice_intersection_careful(ax[:, careful], ay[:, careful], bx[:, careful],
                                                     by[:, careful], orient_a[careful], orient_b[careful])
    intersection = 0.5 * np.maximum(twice, 0.0)

    union = area_a + area_b - intersection
    ok = ~degenerate & (union > 0)
    iou = np.divide(intersection, union, out=np.zeros_like(union), where=ok)
    return np.clip(iou, 0.0, 1.0)


def _squared_edges(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Squared lengths ``(4, n)`` of the edges of quads ``(x, y)`` ``(4, n)`` (``np.hypot`` is far slower)."""
    ex, ey = x[_NEXT] - x, y[_NEXT] - y
    return ex * ex + ey * ey


def _non_convex(x: np.ndarray, y: np.ndarray, squared: np.ndarray) -> np.ndarray:
    """``(n,)`` whether quads ``(x, y)`` ``(4, n)`` turn both ways (e.g. a bow-tie: corners out of order).

    ``squared``: the squared edge lengths ``(4, n)`` (:func:`_squared_edges`). Turns below 1e-9 of the
    product of the edge lengths count as straight, so zero-area quads pass: :func:`jaccard` gives them 0.
    """
    ex, ey = x[_NEXT] - x, y[_NEXT] - y
    turn = ex * ey[_NEXT] - ey * ex[_NEXT]
    slack = 1e-9 * np.sqrt(squared * squared[_NEXT])
    return (turn > slack).any(axis=0) & (turn < -slack).any(axis=0)


def _edge_lines(qx: np.ndarray, qy: np.ndarray, orientation: np.ndarray) -> tuple[np.ndarray, ...]:
    """Edge vectors ``(ex, ey)`` of quad ``q`` ``(4, n)``, both times ``orientation`` (the sign of its
    shoelace area), their lengths, and the ``offset`` with ``ex y - ey x - offset`` = ``|e_j|`` x (signed
    distance of ``(x, y)`` from edge line ``j``, positive inside)."""
    ex, ey = (qx[_NEXT] - qx) * orientation, (qy[_NEXT] - qy) * orientation
    return ex, ey, np.sqrt(ex * ex + ey * ey), ex * qy - ey * qx


def _clipped_edges_cross(px: np.ndarray, py: np.ndarray, qx: np.ndarray, qy: np.ndarray,
                         orient_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum ``(n,)`` of ``cross(start, end)`` of the pieces of the edges of quad ``p`` inside quad ``q``,
    in ``p``'s corner order, and ``(n,)`` whether a corner of ``p`` lies within the tolerance of an edge
    line of ``q`` (then edges may be collinear, which this sum does not handle: see
    :func:`_twice_intersection_careful`).

    ``p`` and ``q`` are ``(4, n)`` corner coordinates; ``orient_q`` the sign of ``q``'s shoelace area.
    Edge ``i`` of ``p`` is ``P_i + t (P_{i+1} - P_i)``, ``t`` in ``[0, 1]``. With ``D_ij`` the distance
    (times ``|e_j|``, positive inside) of ``P_i`` from edge line ``j`` of ``q``, a corner counts as
    outside where ``D_ij < -``:data:`_TOLERANCE` ``|e_j|`` (the slack of the inside test), and the edge
    is inside half-plane ``j`` for ``t >= D_ij / (D_ij - D_i+1,j)`` where its start is outside and for
    ``t <= 1 - D_i+1,j / (D_i+1,j - D_ij)`` where its end is outside (Cyrus-Beck clipping);
    the piece inside all four, ``[t_lo, t_hi]``, has ``cross(start, end) = (t_hi - t_lo) cross(P_i, P_i+1)``.
    A parallel edge gives ``0/0`` (inside: ignored by ``fmax``/``fmin``) or ``-x/0`` (outside: empty).
    """
    ex, ey, length, offset = _edge_lines(qx, qy, orient_q)
    distance = ex * py[:, None] - ey * px[:, None]  # [i, j]: corner i of p, edge line j of q: (4, 4, n)
    distance -= offset
    slack = _TOLERANCE * length
    near = (np.abs(distance) <= slack).any(axis=(0, 1))
    # No |D| within the slack outside the near pairs (recomputed by the caller), so there "outside by more
    # than the slack" is plain D < 0.
    below = np.minimum(distance, 0.0)
    step = distance - distance[_NEXT]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo = np.fmax.reduce(below / step, axis=1)
        t_hi = np.fmin.reduce(below[_NEXT] / step, axis=1)  # = -(1 - t) where the end is outside
    np.fmax(t_lo, 0.0, out=t_lo)
    np.fmin(t_hi, 0.0, out=t_hi)
    t_hi += 1.0
    piece = t_hi - t_lo
    np.maximum(piece, 0.0, out=piece)
    piece *= px * py[_NEXT] - py * px[_NEXT]
    return piece.sum(axis=0), near


def _twice_intersection_careful(ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray,
                                orient_a: np.ndarray, orient_b: np.ndarray) -> np.ndarray:
    """Twice the intersection area ``(n,)`` of quads ``a``, ``b`` ``(4, n)`` whose edges may be collinear.

    The sum of :func:`_clipped_edges_cross` with collinear edges (parallel to :data:`_TOLERANCE` and on
    the other quad's edge line) decided explicitly: an edge of ``a`` collinear with an edge of ``b``
    counts as inside that half-plane when the two run the same way round their quads (a shared boundary,
    counted from ``a`` only) and as outside when they run opposite ways (quads touching from outside,
    no area); an edge of ``b`` collinear with an edge of ``a`` always counts as outside.
    """
    total = np.zeros(ax.shape[1])
    for px, py, qx, qy, orient_p, orient_q, from_a in ((ax, ay, bx, by, orient_a, orient_b, True),
                                                       (bx, by, ax, ay, orient_b, orient_a, False)):
        ex, ey, length, offset = _edge_lines(qx, qy, orient_q)
        dx, dy = (px[_NEXT] - px) * orient_p, (py[_NEXT] - py) * orient_p  # counter-clockwise directions
        distance = ex * py[:, None] - ey * px[:, None] - offset  # (4, 4, n)
        slope = ex * (py[_NEXT] - py)[:, None] - ey * (px[_NEXT] - px)[:, None]
        slack = _TOLERANCE * length
        edge_length = np.hypot(dx, dy)[:, None]
        collinear = (np.abs(slope) <= _TOLERANCE * length * edge_length) & (np.abs(distance) <= slack)
        # a corner within the slack outside counts as on the line (as in the fast path)
        distance = np.where((distance < 0) & (distance >= -slack), 0.0, distance)
        if from_a:
            inside = np.where((ex * dx[:, None] + ey * dy[:, None]) > 0, 1.0, -1.0)
        else:
            inside = -1.0
        distance = np.where(collinear, inside, distance)
        slope = np.where(collinear, 0.0, slope)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -distance / slope
        t_lo = np.maximum(np.where(slope > 0, t, 0.0).max(axis=1), 0.0)
        t_hi = np.minimum(np.where(slope < 0, t, 1.0).min(axis=1), 1.0)
        piece = np.maximum(t_hi - t_lo, 0.0)
        piece[((slope == 0) & (distance < 0)).any(axis=1)] = 0.0
        total += orient_p * (piece * (px * py[_NEXT] - py * px[_NEXT])).sum(axis=0)
    return total
