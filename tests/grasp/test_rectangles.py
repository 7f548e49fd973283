"""Grasp rectangles: conventions, round trips and the exact Jaccard index against hand values and shapely."""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
import shapely

from graspsr_lib.grasp.rectangles import (
    angle_difference,
    corners_to_grasp,
    grasp_to_corners,
    jaccard,
    opening_angle,
    polygon_area,
    wrap_angle,
)

SQRT2 = np.sqrt(2.0)


def box(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    """Axis-aligned rectangle ``(4, 2)``: opening along x, corners clockwise as displayed."""
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def random_pairs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Cornell-like random grasp pairs ``(n, 5)``: close centres, mixed angles and sizes."""
    rng = np.random.default_rng(seed)
    first = np.stack(
        [
            rng.uniform(100, 500, n),
            rng.uniform(100, 400, n),
            rng.uniform(-np.pi, 2 * np.pi, n),
            rng.uniform(20, 100, n),
            rng.uniform(10, 50, n),
        ],
        axis=-1,
    )
    second = first.copy()
    second[:, :2] += rng.normal(0.0, 8.0, (n, 2))
    second[:, 2] += rng.uniform(-np.pi / 2, np.pi / 2, n)
    second[:, 3:] *= rng.uniform(0.5, 1.5, (n, 2))
    return first, second


def shapely_jaccard(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Reference IoU ``(N,)`` of corner pairs ``(N, 4, 2)`` from shapely's exact polygon overlay."""
    polygons_a, polygons_b = shapely.polygons(a), shapely.polygons(b)
    intersection = shapely.area(shapely.intersection(polygons_a, polygons_b))
    return intersection / (shapely.area(polygons_a) + shapely.area(polygons_b) - intersection)


# --- conventions -------------------------------------------------------------------------------------


def test_corners_to_grasp_of_a_known_rectangle() -> None:
    grasp = corners_to_grasp(box(0, 0, 10, 4))
    np.testing.assert_allclose(grasp, [5.0, 2.0, 0.0, 10.0, 4.0])


@pytest.mark.parametrize(
    ("p1", "theta"),
    [
        ((10.0, -10.0), np.pi / 4),  # up and to the right as displayed: anticlockwise, positive
        ((0.0, -10.0), np.pi / 2),  # straight up as displayed
        ((10.0, 10.0), 3 * np.pi / 4),  # down-right is -45 degrees, i.e. 135 after wrapping into [0, pi)
        ((-10.0, 0.0), 0.0),  # pointing left is the same parallel-jaw grasp as pointing right
    ],
)
def test_theta_is_anticlockwise_as_displayed(p1: tuple[float, float], theta: float) -> None:
    p0 = np.zeros(2)
    opening = np.asarray(p1)
    plate = np.array([-opening[1], opening[0]]) * 0.3
    corners = np.stack([p0, opening, opening + plate, plate])
    assert angle_difference(corners_to_grasp(corners)[2], theta) == pytest.approx(0.0, abs=1e-12)
    assert 0.0 <= corners_to_grasp(corners)[2] < np.pi


def test_grasp_to_corners_puts_the_opening_on_p0_p1() -> None:
    corners = grasp_to_corners(np.array([50.0, 40.0, np.pi / 2, 20.0, 6.0]))
    np.testing.assert_allclose(corners[1] - corners[0], [0.0, -20.0], atol=1e-12)  # opening points up
    assert np.linalg.norm(corners[2] - corners[1]) == pytest.approx(6.0)
    np.testing.assert_allclose(corners.mean(axis=0), [50.0, 40.0])
    np.testing.assert_allclose(grasp_to_corners(np.array([5.0, 2.0, 0.0, 10.0, 4.0])), box(0, 0, 10, 4))


def test_round_trip_of_random_grasps_including_theta_outside_0_pi() -> None:
    rng = np.random.default_rng(1)
    n = 1000
    grasps = np.stack(
        [
            rng.uniform(0, 640, n),
            rng.uniform(0, 480, n),
            rng.uniform(-4 * np.pi, 4 * np.pi, n),
            rng.uniform(1, 100, n),
            rng.uniform(1, 50, n),
        ],
        axis=-1,
    )
    back = corners_to_grasp(grasp_to_corners(grasps))
    np.testing.assert_allclose(back[:, [0, 1, 3, 4]], grasps[:, [0, 1, 3, 4]], rtol=1e-12, atol=1e-9)
    assert np.all((back[:, 2] >= 0) & (back[:, 2] < np.pi))
    np.testing.assert_allclose(angle_difference(back[:, 2], grasps[:, 2]), 0.0, atol=1e-9)
    inside = (grasps[:, 2] > 0.01) & (grasps[:, 2] < np.pi - 0.01)
    np.testing.assert_allclose(back[inside, 2], grasps[inside, 2], atol=1e-9)
    # Wrapping theta by pi turns the rectangle half round: the same corners, labelled from p2.
    corners, again = grasp_to_corners(grasps), grasp_to_corners(back)
    same = np.isclose(again, corners, atol=1e-9).all(axis=(1, 2))
    half_turn = np.isclose(again, np.roll(corners, 2, axis=1), atol=1e-9).all(axis=(1, 2))
    assert np.all(same | half_turn) and same.any() and half_turn.any()


def test_leading_shapes_are_kept() -> None:
    grasps = np.tile([10.0, 10.0, 0.3, 8.0, 4.0], (2, 3, 1))
    assert grasp_to_corners(grasps).shape == (2, 3, 4, 2)
    assert corners_to_grasp(grasp_to_corners(grasps)).shape == (2, 3, 5)
    np.testing.assert_allclose(opening_angle(grasp_to_corners(grasps)), 0.3)
    assert jaccard(np.zeros((0, 4, 2)), np.zeros((0, 4, 2))).shape == (0,)


def test_reversed_corner_order_is_the_same_grasp() -> None:
    corners = grasp_to_corners(np.array([300.0, 200.0, 0.7, 60.0, 25.0]))
    # The labellings that keep p0 -> p1 on an opening edge: start at p2, reverse, or both.
    for relabelled in (np.roll(corners, 2, axis=0), corners[::-1], np.roll(corners[::-1], 2, axis=0)):
        np.testing.assert_allclose(corners_to_grasp(relabelled), corners_to_grasp(corners), atol=1e-9)
        assert jaccard(relabelled[None], corners[None])[0] == pytest.approx(1.0, abs=1e-12)


def test_labelling_rotated_by_one_swaps_opening_and_plate() -> None:
    corners = grasp_to_corners(np.array([300.0, 200.0, 0.7, 60.0, 25.0]))
    rotated = np.roll(corners, -1, axis=0)  # p1 -> p2 (a plate) becomes the opening edge p0 -> p1
    original, swapped = corners_to_grasp(corners), corners_to_grasp(rotated)
    assert angle_difference(original[2], swapped[2]) == pytest.approx(np.pi / 2)
    assert swapped[3] == pytest.approx(original[4]) and swapped[4] == pytest.approx(original[3])
    assert jaccard(rotated[None], corners[None])[0] == pytest.approx(1.0, abs=1e-12)  # same polygon


def test_cornell_like_parallelogram_gives_the_opening_edge() -> None:
    # A rectangle from pcd0104cpos.txt (rounded to 1e-3 px, as in the files).
    corners = np.array([[252.0, 274.607], [299.0, 283.0], [304.0, 255.0], [257.0, 246.607]])
    x, y, theta, w, h = corners_to_grasp(corners)
    assert theta == pytest.approx(wrap_angle(np.arctan2(-(283.0 - 274.607), 299.0 - 252.0)))
    assert w == pytest.approx(np.hypot(47.0, 8.393)) and h == pytest.approx(np.hypot(5.0, 28.0))
    assert (x, y) == pytest.approx((278.0, 264.8035))


# --- angles ------------------------------------------------------------------------------------------


def test_wrap_angle_into_zero_pi() -> None:
    wrapped = wrap_angle(np.array([0.0, np.pi, -np.pi / 4, 3 * np.pi / 2, -1e-20, 7 * np.pi + 0.25]))
    np.testing.assert_allclose(wrapped, [0.0, 0.0, 3 * np.pi / 4, np.pi / 2, 0.0, 0.25], atol=1e-12)
    assert np.all(wrapped < np.pi)
    assert wrap_angle(-1e-20) == 0.0  # not pi, as a bare np.mod would give
    assert wrap_angle(np.array(5.0), period=2.0) == pytest.approx(1.0)


def test_angle_difference_wraps_at_pi() -> None:
    assert angle_difference(0.01, np.pi - 0.01) == pytest.approx(0.02)
    assert angle_difference(np.deg2rad(1), np.deg2rad(179)) == pytest.approx(np.deg2rad(2))
    assert angle_difference(0.0, np.pi / 2) == pytest.approx(np.pi / 2)
    assert angle_difference(0.2, 0.2 + 5 * np.pi) == pytest.approx(0.0, abs=1e-12)
    values = angle_difference(np.linspace(-10, 10, 101), np.linspace(3, -7, 101))
    assert np.all((values >= 0) & (values <= np.pi / 2))


# --- areas and the Jaccard index ---------------------------------------------------------------------


def test_polygon_area_either_orientation() -> None:
    assert polygon_area(box(0, 0, 3, 2)) == pytest.approx(6.0)
    assert polygon_area(box(0, 0, 3, 2)[::-1]) == pytest.approx(6.0)
    assert polygon_area(np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])) == pytest.approx(6.0)


def test_jaccard_of_identical_rectangles_is_one() -> None:
    corners = grasp_to_corners(np.array([[320.0, 240.0, 1.1, 45.0, 20.0], [5.0, 5.0, 0.0, 3.0, 2.0]]))
    np.testing.assert_allclose(jaccard(corners, corners), 1.0, atol=1e-12)


def test_jaccard_of_nested_rectangles_is_the_area_ratio() -> None:
    outer = box(0, 0, 10, 8)
    inner = box(2, 3, 5, 5)
    tilted = grasp_to_corners(np.array([5.0, 4.0, 0.5, 4.0, 3.0]))
    result = jaccard(np.stack([outer, inner, outer]), np.stack([inner, outer, tilted]))
    np.testing.assert_allclose(result, [6.0 / 80.0, 6.0 / 80.0, 12.0 / 80.0], rtol=1e-12)


def test_jaccard_of_touching_or_disjoint_rectangles_is_zero() -> None:
    left = box(0, 0, 1, 1)
    others = np.stack([box(1, 0, 2, 1), box(1, 1, 2, 2), box(0, 1, 1, 3), box(5, 5, 6, 6)])
    np.testing.assert_allclose(jaccard(np.stack([left] * 4), others), 0.0, atol=1e-12)


def test_jaccard_of_hand_computed_partial_overlaps() -> None:
    # [0,2]^2 and [1,3]^2: intersection 1, union 4 + 4 - 1 = 7.
    assert jaccard(box(0, 0, 2, 2)[None], box(1, 1, 3, 3)[None])[0] == pytest.approx(1 / 7, rel=1e-12)
    # [0,4]x[0,2] and [3,6]x[1,5]: intersection 1 x 1, union 8 + 12 - 1 = 19.
    assert jaccard(box(0, 0, 4, 2)[None], box(3, 1, 6, 5)[None])[0] == pytest.approx(1 / 19, rel=1e-12)
    # Square of side 2 and the same square turned 45 degrees about its centre: the intersection is a
    # regular octagon, the square less four corner triangles of legs 2 - sqrt2: 4 - 2 (2 - sqrt2)^2 =
    # 8 sqrt2 - 8; union 8 - (8 sqrt2 - 8) = 16 - 8 sqrt2; IoU = (sqrt2 - 1) / (2 - sqrt2) = 1 / sqrt2.
    square = box(-1, -1, 1, 1)
    diamond = SQRT2 * np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    octagon = 8 * SQRT2 - 8
    expected = octagon / (16 - 8 * SQRT2)
    assert expected == pytest.approx(1 / SQRT2)
    assert jaccard(square[None], diamond[None])[0] == pytest.approx(expected, rel=1e-12)
    assert jaccard(diamond[None] + 100.0, square[None, ::-1] + 100.0)[0] == pytest.approx(expected, rel=1e-12)


def test_jaccard_is_symmetric_and_ignores_orientation_and_start_corner() -> None:
    first, second = random_pairs(2000, seed=2)
    a, b = grasp_to_corners(first), grasp_to_corners(second)
    reference = jaccard(a, b)
    np.testing.assert_allclose(jaccard(b, a), reference, atol=1e-12)
    np.testing.assert_allclose(jaccard(a[:, ::-1], np.roll(b, 1, axis=1)), reference, atol=1e-12)
    np.testing.assert_allclose(jaccard(np.roll(a[:, ::-1], 3, axis=1), b[:, ::-1]), reference, atol=1e-12)


def test_jaccard_broadcasts_one_against_many() -> None:
    many = np.stack([box(0, 0, 2, 2), box(1, 1, 3, 3), box(0, 0, 1, 2)])
    np.testing.assert_allclose(jaccard(box(0, 0, 2, 2), many), [1.0, 1 / 7, 0.5], rtol=1e-12)


def test_jaccard_of_degenerate_rectangles_is_zero() -> None:
    flat = grasp_to_corners(np.array([[10.0, 10.0, 0.3, 0.0, 5.0], [10.0, 10.0, 0.3, 4.0, 0.0]]))
    full = grasp_to_corners(np.array([[10.0, 10.0, 0.3, 4.0, 5.0]] * 2))
    np.testing.assert_array_equal(jaccard(flat, full), [0.0, 0.0])
    np.testing.assert_array_equal(jaccard(full, flat), [0.0, 0.0])
    np.testing.assert_array_equal(jaccard(flat, flat), [0.0, 0.0])  # zero-area union is defined as 0
    point = np.zeros((1, 4, 2))
    np.testing.assert_array_equal(jaccard(point, point), [0.0])
    # Distinct collinear corners: the shoelace area is rounding noise of either sign, still zero-area.
    along = np.array([0.0, 1 / 3, 1.0, 2 / 3])[:, None]
    directions = 37.1 * np.stack([np.cos(0.3 + np.arange(5)), np.sin(0.3 + np.arange(5))], axis=-1)
    segments = np.array([101.3, 57.7]) + along[None] * directions[:, None, :]  # (5, 4, 2)
    np.testing.assert_array_equal(jaccard(segments, segments), np.zeros(5))


def test_jaccard_agrees_with_shapely_on_100k_random_pairs() -> None:
    first, second = random_pairs(100_000, seed=3)
    rng = np.random.default_rng(4)
    kind = rng.integers(0, 10, len(first))
    second[kind == 0] = first[kind == 0] + rng.normal(0.0, 0.3, (np.sum(kind == 0), 5))  # near-identical
    second[kind == 1, 0] += 300.0  # disjoint
    second[kind == 2, 3:] = first[kind == 2, 3:] * 0.4  # inside or crossing, sharing the centre
    second[kind == 2, :3] = first[kind == 2, :3]
    a, b = grasp_to_corners(first), grasp_to_corners(second)
    flip = rng.random(len(a)) < 0.5
    a[flip] = a[flip][:, ::-1]  # mix corner orientations and start corners
    b = np.roll(b, 1, axis=1)
    with ThreadPoolExecutor(max_workers=2) as pool:  # shapely's vectorised functions release the GIL
        parts = pool.map(shapely_jaccard, np.array_split(a, 2), np.array_split(b, 2))
        expected = np.concatenate(list(parts))
    partial = (expected > 0.05) & (expected < 0.95)
    assert partial.mean() >= 0.5, f"only {partial.mean():.2%} of the pairs overlap partially"
    assert (expected == 0).any() and (expected > 0.95).any() and np.isclose(expected, 0.16).any()
    np.testing.assert_allclose(jaccard(a, b), expected, rtol=0, atol=1e-9)


# --- bad input ---------------------------------------------------------------------------------------


def test_wrong_shapes_name_the_argument_and_the_expected_shape() -> None:
    good = box(0, 0, 1, 1)[None]
    with pytest.raises(ValueError, match=r"a: expected shape \(\.\.\., 4, 2\).*got \(1, 3, 2\)"):
        jaccard(good[:, :3], good)
    with pytest.raises(ValueError, match=r"b: expected shape \(\.\.\., 4, 2\).*got \(4,\)"):
        jaccard(good, np.zeros(4))
    with pytest.raises(ValueError, match=r"a and b: expected corners \(N, 4, 2\) of the same N"):
        jaccard(np.stack([good[0]] * 2), np.stack([good[0]] * 3))
    with pytest.raises(ValueError, match=r"corners: expected shape \(\.\.\., 4, 2\)"):
        corners_to_grasp(np.zeros((3, 5)))
    with pytest.raises(ValueError, match=r"grasps: expected shape \(\.\.\., 5\)"):
        grasp_to_corners(np.zeros((3, 4, 2)))
    with pytest.raises(ValueError, match=r"corners: expected shape \(\.\.\., K, 2\) with K >= 3"):
        polygon_area(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="period"):
        wrap_angle(1.0, period=0.0)


def test_non_finite_negative_and_out_of_order_corners_are_rejected() -> None:
    good = box(0, 0, 2, 1)
    nan = good.copy()
    nan[2, 1] = np.nan
    with pytest.raises(ValueError, match=r"b: expected finite values, got nan at index \(0, 2, 1\)"):
        jaccard(good[None], nan[None])
    with pytest.raises(ValueError, match=r"grasps: expected opening w >= 0"):
        grasp_to_corners(np.array([1.0, 1.0, 0.0, -2.0, 1.0]))
    bow_tie = good[[0, 2, 1, 3]]
    with pytest.raises(ValueError, match=r"a: the quad of pair \(1,\) is not convex"):
        jaccard(np.stack([good, bow_tie]), np.stack([good, good]))


def test_fast_wraps_give_the_values_of_wrap_angle() -> None:
    """The metric's angle paths (``_wrap_half_turn`` inside ``opening_angle``, ``opening_angle_difference``)
    give exactly :func:`wrap_angle`'s / :func:`angle_difference`'s values, edge angles included."""
    from graspsr_lib.grasp.rectangles import _wrap_half_turn, angle_difference, opening_angle_difference, wrap_angle

    rng = np.random.default_rng(3)
    edges = np.array([-np.pi, np.nextafter(-np.pi, 0), -1e-300, -0.0, 0.0, 1e-300, np.nextafter(np.pi, 0), np.pi])
    theta = np.concatenate([rng.uniform(-np.pi, np.pi, 100_000), edges, -np.logspace(-20, 0, 50)])
    np.testing.assert_array_equal(_wrap_half_turn(theta), wrap_angle(theta))
    for scalar in (-0.0, -1.0, 3.0, np.float64(-2.0)):
        assert float(_wrap_half_turn(scalar)) == float(wrap_angle(scalar))
    a, b = wrap_angle(rng.uniform(-10, 10, 50_000)), wrap_angle(rng.uniform(-10, 10, 50_000))
    np.testing.assert_array_equal(opening_angle_difference(a, b), angle_difference(a, b))
