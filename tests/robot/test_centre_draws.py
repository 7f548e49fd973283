"""Aligned candidates with several centre draws keep the narrowest (the thin parts Cornell grasps)."""
from __future__ import annotations

import numpy as np
import pytest

from graspsr_lib.robot import labeller


def _hammer_like() -> labeller.HeightMap:
    """A 2 mm grid: a 30 x 180 mm handle and a 90 x 90 mm head (footprint and 30 mm heights)."""
    footprint = np.zeros((120, 160), bool)
    footprint[45:60, 10:100] = True    # handle: 15 cells = 30 mm wide
    footprint[15:60 + 30, 100:145] = True  # head: 45 cells = 90 mm wide
    return labeller.HeightMap((0.0, 0.0), 0.002, np.where(footprint, 0.03, 0.0).astype(np.float32), footprint)


@pytest.mark.parametrize("seed", range(6))
def test_more_draws_never_give_a_wider_aligned_opening_for_the_same_seed(seed):
    hmap, gripper = _hammer_like(), labeller.LabellingGripper()
    one = labeller.LabellerConfig(clearance_m=(0.0, 0.0), centre_draws=1)
    four = labeller.LabellerConfig(clearance_m=(0.0, 0.0), centre_draws=4)
    a = labeller.sample_candidate(hmap, gripper, one, np.random.default_rng(seed), "aligned")
    b = labeller.sample_candidate(hmap, gripper, four, np.random.default_rng(seed), "aligned")
    assert a is not None and b is not None
    assert b.opening_m <= a.opening_m + 1e-12


def test_draws_shift_the_openings_towards_the_handle():
    hmap, gripper = _hammer_like(), labeller.LabellingGripper()
    medians = {}
    for draws in (1, 4):
        config = labeller.LabellerConfig(clearance_m=(0.0, 0.0), centre_draws=draws)
        rng = np.random.default_rng(0)
        widths = [g.opening_m for g in (labeller.sample_candidate(hmap, gripper, config, rng, "aligned")
                                        for _ in range(200)) if g is not None]
        medians[draws] = float(np.median(widths))
    assert medians[4] < 0.045 < medians[1]  # the handle is 30 mm across, the head 90 mm


def test_bad_labelling_settings_are_refused():
    with pytest.raises(ValueError, match="centre_draws = 0"):
        labeller.LabellerConfig(centre_draws=0)
    with pytest.raises(ValueError, match="clearance_m"):
        labeller.LabellerConfig(clearance_m=(0.02, 0.01))
