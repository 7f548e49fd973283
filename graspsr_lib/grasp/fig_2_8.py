"""Fig 2.8 as the thesis uses it: on the same image, each row's top-5 multigrasp detections, marked correct or not.

The thesis reads Fig 2.8 as "low resolution and simple networks miss small graspable areas". To show it, every
row's detector proposes its 5 most probable grasps after rectangle NMS (:func:`~graspsr_lib.grasp.inference.
multigrasp`) on the label-free evaluation crop of the same test image, and each proposal is marked correct or
incorrect by the rectangle metric against the image's positives (Jaccard above the threshold and angle within
30 degrees, as a top-1 grasp is scored). :func:`marked_detections` computes one panel;
:func:`marked_detections_figure` draws the panels on the 360 crop: correct proposals solid green, incorrect
ones dashed magenta, both with a black outline so that they read on the white plate and on dark objects alike,
each numbered by its rank; the ground-truth positives thin and light underneath.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import matplotlib.patheffects as pe
import numpy as np
import torch
from matplotlib.figure import Figure

from graspsr_lib.common.figures import new_figure
from graspsr_lib.grasp.crop import CroppedSample
from graspsr_lib.grasp.detector import GraspDetector
from graspsr_lib.grasp.draw import draw_grasps
from graspsr_lib.grasp.inference import multigrasp
from graspsr_lib.grasp.metric import rectangle_metric
from graspsr_lib.grasp.training import network_input

CORRECT_COLOR = "#00c000"
INCORRECT_COLOR = "#ff00ff"
TRUTH_COLOR = "#4f9fff"


class MarkedDetections(NamedTuple):
    """One row's proposals on one image: ``corners`` ``(K, 4, 2)`` in the pixels of the crop they are mapped
    to, ``probability`` ``(K,)``, ``correct`` ``(K,)`` bool (rectangle metric against the positives)."""

    corners: np.ndarray
    probability: np.ndarray
    correct: np.ndarray


def marked_detections(model: GraspDetector, sample: CroppedSample, channels: str, *, k: int = 5,
                      jaccard_threshold: float = 0.25, display: CroppedSample | None = None) -> MarkedDetections:
    """The top-``k`` multigrasp proposals of ``model`` on the crop ``sample`` (at the model's input size), each
    marked by the rectangle metric at ``jaccard_threshold`` against ``sample.positives``; corners in
    ``display``'s crop pixels when given (e.g. the 360 crop of the same image, for a 224 model), else in
    ``sample``'s. An unscorable sample (no positive in the crop) marks every proposal incorrect."""
    device = next(model.parameters()).device
    model.eval()
    with torch.no_grad():
        x = torch.from_numpy(network_input(sample, channels))[None].to(device)
        found = multigrasp(model.decode(model(x).float()), k=k)[0]
    corners = found.corners
    if len(corners) and sample.scorable:
        correct = rectangle_metric(corners, [sample.positives] * len(corners), jaccard_threshold=jaccard_threshold)
    else:
        correct = np.zeros(len(corners), dtype=bool)
    if display is not None and len(corners):
        corners = display.window.to_crop(sample.window.to_image(corners))
    return MarkedDetections(np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2), found.probability,
                            np.asarray(correct, dtype=bool))


def _outlined(collections: Sequence, width: float) -> None:
    for lines in collections:
        lines.set_path_effects([pe.Stroke(linewidth=width + 1.6, foreground="black"), pe.Normal()])


def marked_detections_figure(rgb: np.ndarray, positives: np.ndarray, panels: Sequence[tuple[str, MarkedDetections]],
                             *, ncols: int = 4, panel_width_in: float = 2.3, title: str | None = None) -> Figure:
    """Fig 2.8: the crop ``rgb`` ``(S, S, 3)`` once per row with its proposals (see the module) over the
    ground-truth ``positives`` ``(P, 4, 2)`` (crop pixels); panel titles ``"<row>: c/K correct"``."""
    if not panels:
        raise ValueError("marked_detections_figure needs at least one (row label, MarkedDetections) panel")
    nrows = math.ceil(len(panels) / ncols)
    fig, axes = new_figure(ncols * panel_width_in, nrows * (panel_width_in + 0.3) + 0.35, nrows=nrows, ncols=ncols,
                           squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for ax, (label, marked) in zip(axes.ravel(), panels):
        ax.imshow(rgb)
        if len(positives):
            draw_grasps(ax, positives, color=TRUTH_COLOR, linewidth=0.5, plate_linewidth=0.7)
        for rank in range(len(marked.corners) - 1, -1, -1):  # the most probable drawn last, on top
            quad, ok = marked.corners[rank : rank + 1], bool(marked.correct[rank])
            colour = CORRECT_COLOR if ok else INCORRECT_COLOR
            lines = draw_grasps(ax, quad, color=colour, linewidth=1.3, plate_linewidth=2.2)
            if not ok:
                for collection in lines:
                    collection.set_linestyle((0, (3, 1.5)))
            _outlined(lines, 1.8)
            centre = quad[0].mean(axis=0)
            ax.text(centre[0], centre[1], str(rank + 1), fontsize=5.5, ha="center", va="center", color="black",
                    bbox={"boxstyle": "circle,pad=0.15", "facecolor": colour, "edgecolor": "black", "linewidth": 0.5})
        ax.set_xlim(0, rgb.shape[1])
        ax.set_ylim(rgb.shape[0], 0)
        ax.set_title(f"{label}: {int(marked.correct.sum())}/{len(marked.correct)} correct", fontsize=6.5)
    fig.suptitle(title or "top-5 proposals per row: solid green correct, dashed magenta incorrect "
                          "(rectangle metric), blue: ground truth; numbers: rank", fontsize=7)
    return fig
