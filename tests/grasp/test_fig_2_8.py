"""Fig 2.8: each row's top-5 proposals marked by the rectangle metric, mapped to the 360 crop, drawn legibly."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from matplotlib.colors import to_rgba

from graspsr_lib.grasp.fig_2_8 import (
    CORRECT_COLOR,
    INCORRECT_COLOR,
    MarkedDetections,
    marked_detections,
    marked_detections_figure,
)
from graspsr_lib.grasp.fit_check import bar_images
from graspsr_lib.grasp.metric import rectangle_metric
from graspsr_lib.grasp.training import DetectorSpec, evaluation_samples


def test_marked_detections_are_the_metric_of_each_proposal_in_the_display_crop() -> None:
    image = bar_images(1, seed=3)[0]
    model = DetectorSpec("darknet19", 224, width_mult=0.125).build(0)
    with torch.no_grad():  # random output biases: proposals of several sizes and probabilities
        model.detection.bias.normal_(0.0, 1.0)
    sample, display = evaluation_samples([image], 224)[0], evaluation_samples([image], 360)[0]
    marked = marked_detections(model, sample, "rgb", k=5)
    assert marked.corners.shape == (5, 4, 2) and marked.correct.shape == (5,)
    assert np.all(np.diff(marked.probability) <= 0)  # most probable first
    expected = rectangle_metric(marked.corners, [sample.positives] * 5, jaccard_threshold=0.25)
    assert np.array_equal(marked.correct, expected)
    # a proposal equal to the ground truth is correct: the marks are not all False by construction
    perfect = rectangle_metric(sample.positives[:1], [sample.positives], jaccard_threshold=0.25)
    assert perfect.all()
    shown = marked_detections(model, sample, "rgb", k=5, display=display)
    assert np.allclose(shown.corners, marked.corners * 360 / 224)  # same window, 224 -> 360 pixels
    assert np.array_equal(shown.correct, marked.correct)


def test_figure_draws_one_panel_per_row_with_outlined_marks() -> None:
    image = bar_images(1, seed=1)[0]
    display = evaluation_samples([image], 360)[0]
    truth = display.positives
    marked = MarkedDetections(np.concatenate([truth, truth + 40.0]), np.array([0.9, 0.5]), np.array([True, False]))
    fig = marked_detections_figure(display.rgb, truth, [("row A", marked), ("row B", marked)], ncols=2)
    axes = [ax for ax in fig.axes if ax.images]
    assert len(axes) == 2 and axes[0].get_title() == "row A: 1/2 correct"
    colours = {tuple(np.round(c.get_colors()[0], 3)) for c in axes[0].collections}
    assert tuple(np.round(to_rgba(CORRECT_COLOR), 3)) in colours and tuple(np.round(to_rgba(INCORRECT_COLOR), 3)) in colours
    outlined = [c for c in axes[0].collections if c.get_path_effects()]
    assert len(outlined) == 4  # opening and plate edges of both proposals carry the black outline
    with pytest.raises(ValueError, match="at least one"):
        marked_detections_figure(display.rgb, truth, [])
