"""The tuning / report halves of the real subset (by object), Wilson intervals and paired comparisons."""
from __future__ import annotations

import numpy as np
import pytest

from graspsr_lib.grasp import real_halves
from graspsr_lib.grasp.paired_comparison import mcnemar_exact_p, paired_comparison, smallest_resolvable_points


def test_halves_alternate_over_sorted_objects_and_never_share_one():
    halves = real_halves.object_halves([38, 26, 27, 27, 30, 29, 28])
    assert halves == {"tuning": [26, 28, 30], "report": [27, 29, 38]}
    with pytest.raises(ValueError, match="expected >= 2"):
        real_halves.object_halves([5, 5])


def test_the_shared_subset_splits_into_26_and_23_images(cornell_reference):
    tuning = real_halves.half_image_ids(cornell_reference, "tuning")
    report = real_halves.half_image_ids(cornell_reference, "report")
    assert (len(tuning), len(report)) == (26, 23) and not set(tuning) & set(report)
    assert sorted(tuning + report) == real_halves.half_image_ids(cornell_reference, "all")
    with pytest.raises(ValueError, match="half = 'test'"):
        real_halves.half_image_ids(cornell_reference, "test")


def test_wilson_interval_known_values():
    low, high = real_halves.wilson_interval(23, 49)
    assert (low, high) == pytest.approx((0.3370, 0.6062), abs=1e-3)  # by hand: centre 0.4716, half 0.1346
    assert real_halves.wilson_interval(0, 10)[0] == 0.0 and real_halves.wilson_interval(10, 10)[1] == 1.0
    with pytest.raises(ValueError, match="successes = 11, n = 10"):
        real_halves.wilson_interval(11, 10)
    assert real_halves.proportion_record(9, 10)["rate"] == pytest.approx(0.9)


def test_paired_comparison_counts_discordant_images():
    a = np.array([True] * 10 + [False] * 5 + [True] * 5)
    b = np.array([False] * 10 + [False] * 5 + [True] * 5)
    c = paired_comparison(a, b, seed=0)
    assert (c["only_a"], c["only_b"], c["n"]) == (10, 0, 20)
    assert c["difference_points"] == pytest.approx(50.0)
    assert c["mcnemar_p"] == pytest.approx(2 * 0.5 ** 10)
    assert c["bootstrap_low"] > 0 < c["bootstrap_high"]
    same = paired_comparison(a, a)
    assert same["difference_points"] == 0 and same["mcnemar_p"] == 1.0
    with pytest.raises(ValueError, match="expected the same images"):
        paired_comparison(a, b[:5])
    with pytest.raises(ValueError, match="1-D bool"):
        paired_comparison(a.astype(int), b)


def test_49_images_cannot_resolve_differences_under_about_10_points():
    assert mcnemar_exact_p(5, 0) > 0.05 > mcnemar_exact_p(6, 0)
    assert smallest_resolvable_points(49) == pytest.approx(600 / 49)
    assert smallest_resolvable_points(23) > 25
