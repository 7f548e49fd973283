"""Chapter III figures: crop PSNR in the panels, Fig 1.3 inputs, learning curves."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from graspsr_lib.common.figures import render_figure
from graspsr_lib.sr import figures as srfig
from graspsr_lib.sr.embedded import load_embedded
from graspsr_lib.sr.metrics import psnr
from graspsr_lib.sr.protocol import bicubic_downscale


def test_the_panel_value_is_the_psnr_of_the_crop_shown() -> None:
    hr = load_embedded("coffee")[:128, :160]
    noisy = hr.copy()
    noisy[:16] = 0  # damage outside the centred 64 px crop only
    top, left, side = srfig.centre_crop_box(hr.shape, 64, 8)
    assert srfig.crop_psnr(noisy, hr, crop_px=64) == psnr(noisy[top:top + side, left:left + side],
                                                          hr[top:top + side, left:left + side], channel="rgb", shave=0)
    assert srfig.crop_psnr(noisy, hr, crop_px=64) > psnr(noisy, hr, channel="rgb", shave=0) + 10
    pair = SimpleNamespace(name="coffee", hr=hr, lr=bicubic_downscale(hr, 4))
    rows = srfig.figure_rows([pair], {("damaged", "coffee"): noisy}, ["damaged"], ["coffee"], input_label="x4 input",
                             crop_px=64)
    labels = [(label, value) for label, _, value in rows[0][1]]
    assert labels[0] == ("x4 input", None) and labels[-1] == ("HR", None)
    assert labels[1] == ("damaged", srfig.crop_psnr(noisy, hr, crop_px=64))
    fig = srfig.comparison_figure(rows, crop_px=64)
    assert "crop" in fig.axes[1].get_title() and render_figure(fig, "png")[:4] == b"\x89PNG"


def test_input_crops_figure_shows_each_input_at_its_own_scale() -> None:
    hr = load_embedded("astronaut")[:200, :200]
    fig = srfig.input_crops_figure([("astronaut", hr, [("x8 bicubic", bicubic_downscale(hr, 8)),
                                                       ("mild x4", bicubic_downscale(hr, 4))])], crop_px=96)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles == ["astronaut: HR", "x8 bicubic (12x12 px)", "mild x4 (24x24 px)"]
    with pytest.raises(ValueError, match="astronaut: odd: LR image 90x70 px is not an integer fraction of HR 200x200 px"):
        srfig.input_crops_figure([("astronaut", hr, [("odd", hr[:70, :90])])])


def test_learning_curves_one_panel_per_role_one_line_per_module() -> None:
    modules = {"sr8to4": SimpleNamespace(validation=[(100, 25.0), (200, 25.4)]),
               "sr4to2": SimpleNamespace(validation=[(100, 27.0), (200, 27.2)]),
               "edsr_x4": SimpleNamespace()}
    roles = {"sr8to4": "track 1, x2 modules", "sr4to2": "track 1, x2 modules", "edsr_x4": "EDSR baseline x4"}
    panels = srfig.curve_panels(modules, roles)
    assert list(panels) == ["track 1, x2 modules", "EDSR baseline x4"]
    assert panels["track 1, x2 modules"][0] == ("sr8to4", [(100, 25.0), (200, 25.4)])
    assert panels["EDSR baseline x4"] == [("edsr_x4", [])]
    fig = srfig.learning_curves_figure(panels)
    first, second = fig.axes[0], fig.axes[1]
    assert len(first.get_lines()) == 2 and first.get_title() == "track 1, x2 modules"
    assert [t.get_text() for t in second.texts] == ["no validation curve recorded"]
    assert render_figure(fig, "pdf")[:4] == b"%PDF"
    with pytest.raises(ValueError, match="at least one panel"):
        srfig.learning_curves_figure({})


def test_lr_inputs_figure_of_01_still_draws_bicubic_inputs() -> None:
    fig = srfig.lr_inputs_figure([("coffee", load_embedded("coffee"))], scales=(8, 4), crop_px=64)
    assert [ax.get_title() for ax in fig.axes] == ["coffee: HR", "bicubic x8 input (8x8 px)", "bicubic x4 input (16x16 px)"]
    assert np.asarray(fig.axes[1].images[0].get_array()).shape[:2] == (8, 8)
