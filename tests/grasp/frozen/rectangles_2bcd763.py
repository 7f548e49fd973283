# FROZEN COPY of graspsr_lib/grasp/rectangles.py at commit 2bcd763 (before issue 16): the reference the faster
# implementation must reproduce boolean for boolean (tests/grasp/test_metric_reference.py). Test-only; do not edit.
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
_CHUNK = 1024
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

    The intersection polygon is computed exactly (up to float rounding), without rasterisation: its
    vertices are the corners of each quad lying inside the other and the crossings of their edges; they
    are ordered by angle about their mean and measured with the shoelace formula (it agrees with shapely's
    polygon overlay to 1e-9). Corners may run either way round and start at any corner. Rectangles that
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
    for name, x, y in (("a", ax, ay), ("b", bx, by)):
        bad = _non_convex(x, y)
        if bad.any():
            first_bad = int(np.argmax(bad))
            index = tuple(int(i) for i in np.unravel_index(start + first_bad, leading))
            corners = np.stack([x[:, first_bad], y[:, first_bad]], axis=-1).tolist()
            raise ValueError(
                f"{name}: the quad of pair {index} is not convex: {corners}; expected the 4 corners in "
                "order round the rectangle (either direction)"
            )
    # Work relative to a's centre in units of the pair's longest edge: the tolerances become relative.
    longest_a = np.hypot(ax[_NEXT] - ax, ay[_NEXT] - ay).max(axis=0)
    longest_b = np.hypot(bx[_NEXT] - bx, by[_NEXT] - by).max(axis=0)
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

    a_in_b = _inside(ax, ay, bx, by, np.sign(signed_b))
    b_in_a = _inside(bx, by, ax, ay, np.sign(signed_a))
    cross_x, cross_y, crossing = _edge_crossings(ax, ay, bx, by)
    points_x = np.concatenate([ax, bx, cross_x])  # (24, n)
    points_y = np.concatenate([ay, by, cross_y])
    valid = np.concatenate([a_in_b, b_in_a, crossing])
    intersection = _convex_polygon_area(points_x, points_y, valid)

    union = area_a + area_b - intersection
    ok = ~degenerate & (union > 0)
    iou = np.divide(intersection, union, out=np.zeros_like(union), where=ok)
    return np.clip(iou, 0.0, 1.0)


def _non_convex(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(n,)`` whether quads ``(x, y)`` ``(4, n)`` turn both ways (e.g. a bow-tie: corners out of order).

    Turns below 1e-9 of the product of the edge lengths count as straight, so zero-area quads pass:
    :func:`jaccard` gives them 0.
    """
    ex, ey = x[_NEXT] - x, y[_NEXT] - y
    length = np.hypot(ex, ey)
    turn = ex * ey[_NEXT] - ey * ex[_NEXT]
    slack = 1e-9 * length * length[_NEXT]
    return (turn > slack).any(axis=0) & (turn < -slack).any(axis=0)


def _inside(px: np.ndarray, py: np.ndarray, qx: np.ndarray, qy: np.ndarray, orientation: np.ndarray) -> np.ndarray:
    """Whether each point ``(px, py)`` ``(k, n)`` lies in the convex quad ``(qx, qy)`` ``(4, n)``, boundary included.

    ``orientation`` ``(n,)`` is the sign of the quad's shoelace area; the test is the signed distance
    to each edge line, which is non-negative on the inner side.
    """
    ex, ey = qx[_NEXT] - qx, qy[_NEXT] - qy
    length = np.hypot(ex, ey)
    factor = orientation / np.where(length > 0, length, 1.0)
    normal_x, normal_y = -ey * factor, ex * factor  # (4, n), zero for a zero-length edge
    offset = normal_x * qx + normal_y * qy
    distance = normal_x[:, None] * px[None] + normal_y[:, None] * py[None] - offset[:, None]  # (4, k, n)
    return distance.min(axis=0) >= -_TOLERANCE


def _edge_crossings(
    ax: np.ndarray, ay: np.ndarray, bx: np.ndarray, by: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crossings ``(16, n)`` (x, y, valid) of every edge of quad ``a`` with every edge of quad ``b`` ``(4, n)``.

    Parallel edges give no crossing (the ends of their overlap are corners found by :func:`_inside`). The
    position along the edge of ``a`` comes from the line intersection; the position along the edge of
    ``b`` is the projection of that point, which stays accurate for nearly parallel edges.
    """
    rx, ry = (ax[_NEXT] - ax)[:, None], (ay[_NEXT] - ay)[:, None]  # edge i of a: (4, 1, n)
    sx, sy = (bx[_NEXT] - bx)[None], (by[_NEXT] - by)[None]  # edge j of b: (1, 4, n)
    start_x, start_y = ax[:, None], ay[:, None]
    offset_x, offset_y = bx[None] - start_x, by[None] - start_y  # (4, 4, n)
    denominator = rx * sy - ry * sx
    parallel = denominator == 0
    t = (offset_x * sy - offset_y * sx) / np.where(parallel, 1.0, denominator)
    x = start_x + t * rx
    y = start_y + t * ry
    s_squared = sx * sx + sy * sy
    u = ((x - bx[None]) * sx + (y - by[None]) * sy) / np.where(s_squared > 0, s_squared, 1.0)
    low, high = -_TOLERANCE, 1.0 + _TOLERANCE
    valid = ~parallel & (t >= low) & (t <= high) & (u >= low) & (u <= high)
    n = ax.shape[1]
    return x.reshape(16, n), y.reshape(16, n), valid.reshape(16, n)


def _convex_polygon_area(x: np.ndarray, y: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Area ``(n,)`` of the convex polygon whose vertices are the ``valid`` points ``(x, y)`` ``(k, n)``.

    The valid points all lie on the boundary of one convex polygon (duplicates allowed), so sorting
    them by angle about their mean orders them round it. Invalid points are moved to the mean (the
    origin of the shoelace sum) and sorted last, where their terms vanish; the closing edge from the
    last valid point back to the first is added explicitly.
    """
    k, n = x.shape
    count = valid.sum(axis=0)
    inverse = 1.0 / np.maximum(count, 1)
    dx = (x - (x * valid).sum(axis=0) * inverse) * valid
    dy = (y - (y * valid).sum(axis=0) * inverse) * valid
    angle = np.arctan2(dy, dx)
    angle[~valid] = 4.0  # beyond pi: invalid points sort last
    order = np.argsort(angle.T, axis=1)  # (n, k): sorting along contiguous rows is faster
    order *= n
    order += np.arange(n)[:, None]
    sorted_x, sorted_y = dx.ravel()[order], dy.ravel()[order]
    twice_area = (sorted_x[:, :-1] * sorted_y[:, 1:] - sorted_x[:, 1:] * sorted_y[:, :-1]).sum(axis=1)
    rows, last = np.arange(n), np.maximum(count - 1, 0)
    twice_area += sorted_x[rows, last] * sorted_y[:, 0] - sorted_x[:, 0] * sorted_y[rows, last]
    return 0.5 * np.abs(twice_area)
