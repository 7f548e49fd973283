"""Object sizes of the real Cornell subset, stored as constants with their provenance (issue 12, item 1).

Users do not have the real subset, and a dataset must not depend on whether it is present (its cache key
would change with the machine), so the object families are sized from these stored numbers. They are
:func:`graspsr_lib.grasp.gap_statistics.object_sizes_m` of the shared subset (``../shared/data/cornell``,
images pcd0100-pcd0148, 13 objects: remote, stapler, two sun glasses, two shoes, flashlight, mouse, tape,
marker, three boxes), measured with ``benchmarks/bench_gap_statistics.py --sizes`` at commit time of this
file; ``tests/robot/test_families.py`` re-measures them when the subset is present and fails when they
drift by more than 1 mm (1 cm^2 for areas).

The lengths and widths are those of each image's object mask as the tilted camera sees it (flanks and
contact shadows included), so they run about 10% above the objects' top-view extents; they are the
target of the families' top-view extents only to that accuracy.
"""
from __future__ import annotations

CORNELL_SUBSET_SIZES_M: dict[str, dict[str, float]] = {
    "length_m": {"p10": 0.125, "p25": 0.165, "p50": 0.211, "p75": 0.288, "p90": 0.337},
    "width_m": {"p10": 0.037, "p25": 0.070, "p50": 0.105, "p75": 0.142, "p90": 0.192},
    "area_m2": {"p10": 0.0046, "p25": 0.0067, "p50": 0.0120, "p75": 0.0264, "p90": 0.0462},
    "opening_m": {"p10": 0.038, "p25": 0.047, "p50": 0.076, "p75": 0.106, "p90": 0.132},
}
"""Percentiles (10, 25, 50, 75, 90) over the 49 images (opening: over the 227 positive rectangles)."""

CORNELL_SUBSET_SOURCE = (
    "graspsr_lib.grasp.gap_statistics.object_sizes_m on the shared Cornell subset pcd0100-pcd0148 "
    "(49 images, 13 objects), mask from colour and depth, metres at the mask's median range"
)
