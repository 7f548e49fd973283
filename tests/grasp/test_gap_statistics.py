"""Gap statistics: the object mask on a synthetic scene, the per-image statistics, the gap table, the figure,
and the real subset."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from graspsr_lib.grasp import gap_statistics as gs


def _scene(height_m: float = 0.03, colour=(200, 30, 30)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 640x480 white plate 1 m away with a 60 x 20 px object standing ``height_m`` above it."""
    rgb = np.full((480, 640, 3), (215, 200, 198), np.uint8)
    rgb[230:250, 290:350] = colour
    v, u = np.mgrid[0:480, 0:640]
    rays = np.sqrt(1 + ((u - 319.5) / 525) ** 2 + ((v - 239.5) / 525) ** 2)
    z = np.ones((480, 640))
    z[230:250, 290:350] -= height_m
    positive = np.array([[[320, 225], [320, 255], [310, 255], [310, 225]]], float)
    return rgb, (z * rays).astype(np.float32), positive


def test_mask_finds_a_coloured_object_and_a_white_raised_one():
    rgb, depth, pos = _scene()
    mask = gs.object_mask(rgb, depth, pos, np.zeros((0, 4, 2)))
    assert mask.sum() == pytest.approx(60 * 20, rel=0.1) and mask[240, 320]
    white, depth, pos = _scene(colour=(215, 200, 198))
    assert gs.object_mask(white, depth, pos, np.zeros((0, 4, 2))).sum() == pytest.approx(1200, rel=0.15)
    flat, flat_depth, pos = _scene(height_m=0.0, colour=(215, 200, 198))
    assert gs.object_mask(flat, flat_depth, pos, np.zeros((0, 4, 2))).sum() == 0
    with pytest.raises(ValueError, match="rgb"):
        gs.object_mask(rgb[..., 0], depth, pos, pos)


def test_image_statistics_keys_and_values():
    rgb, depth, pos = _scene()
    stats = gs.image_statistics(rgb, depth, pos, np.zeros((0, 4, 2)))
    assert set(stats) == set(gs.IMAGE_STATISTICS)
    assert stats["mask_length_px"] == pytest.approx(60, abs=2) and stats["mask_width_px"] == pytest.approx(20, abs=2)
    assert stats["plate_r"] == 215 and stats["object_saturation"] > 0.7 and stats["positives"] == 1


def test_gap_table_is_zero_for_the_reference_and_grows_with_a_shift():
    rng = np.random.default_rng(0)
    frame = pd.DataFrame({name: rng.normal(10, 1, 50) for name in gs.IMAGE_STATISTICS})
    shifted = frame + 2.0
    table = gs.gap_table({"real": (frame, np.arange(10.0)), "same": (frame.copy(), np.arange(10.0)),
                          "shifted": (shifted, np.arange(10.0) + 5)}, reference="real")
    value = table[table.statistic == "value"].set_index("source")
    assert value.loc["real", "gap"] == 0 and value.loc["same", "gap"] == 0
    assert value.loc["shifted", "gap"] == pytest.approx(2.0 / frame["value"].std(ddof=0), rel=1e-6)
    assert table[(table.statistic == "opening_width_px") & (table.source == "shifted")].gap.iloc[0] > 1
    with pytest.raises(ValueError, match="reference"):
        gs.gap_table({"a": (frame, np.arange(3.0))}, reference="real")
    fig = gs.gap_figure({"real": (frame, np.arange(10.0)), "shifted": (shifted, np.arange(10.0) + 5)})
    assert len([ax for ax in fig.axes if ax.get_title()]) == len(gs.GAP_FIGURE_STATISTICS)


def test_real_subset_statistics(cornell_reference):
    frame, widths = gs.dataset_statistics(cornell_reference)
    assert len(frame) == 49 and len(widths) == 227
    assert (frame.mask_area_px > 300).all() and 2000 < frame.mask_area_px.median() < 6000
    assert frame.plate_r.median() > frame.plate_b.median()
