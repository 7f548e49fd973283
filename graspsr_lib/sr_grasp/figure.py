"""The figure: a scene seen at x4, brought back by bicubic and by SR, beside the 360 camera, with detections.

Each row of the figure is one scene; its panels (left to right) are the x4 camera view (90x90, shown at the
crop's size), bicubic, the SR front end, and the 360 crop, each with Ours(360)'s top-k detections after NMS
(thick: the top-1, green when it is correct by the rectangle metric at Jaccard 25%, red otherwise) over the
ground-truth positives (thin grey).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from graspsr_lib.common.figures import new_figure
from graspsr_lib.grasp.crop import CROP_SIZE_PX, CropWindow, CroppedSample
from graspsr_lib.grasp.draw import draw_grasps
from graspsr_lib.grasp.inference import detect_in_window
from graspsr_lib.grasp.metric import rectangle_metric
from graspsr_lib.grasp.training import GraspDetector
from graspsr_lib.sr_grasp.cameras import Camera, camera_image
from graspsr_lib.sr_grasp.front_ends import FrontEnd


@dataclass(frozen=True)
class Panel:
    """One panel: ``title``, the uint8 image shown, the detections' ``corners`` ``(K, 4, 2)`` in 360 crop pixels
    (empty for the camera view) and whether the top-1 is ``correct``."""

    title: str
    image: np.ndarray
    corners: np.ndarray
    correct: bool | None


def scene_panels(model: GraspDetector, sample: CroppedSample, camera: Camera, front_ends: Sequence[FrontEnd], *,
                 seed: int, image_id: int, k: int = 3) -> list[Panel]:
    """The panels of one scene: the camera view, each front end's restoration, the 360 crop, with detections."""
    view = camera_image(sample.rgb, camera, seed=seed, image_id=image_id)
    window = CropWindow(0, 0, size=CROP_SIZE_PX, output_size=CROP_SIZE_PX)
    panels = [Panel(f"{camera.name} camera ({view.shape[0]} px)", view, np.zeros((0, 4, 2)), None)]
    for title, image in [*((end.label, end.restore(view)) for end in front_ends), ("360 camera", sample.rgb)]:
        found = detect_in_window(model, image, sample.depth, window, k=k)
        correct = None
        if len(found.grasps) and len(sample.positives):
            correct = bool(rectangle_metric(found.grasps[:1], [sample.positives], jaccard_threshold=0.25)[0])
        panels.append(Panel(title, image, found.corners, correct))
    return panels


def x4_figure(scenes: Sequence[tuple[str, CroppedSample, list[Panel]]], *, panel_in: float = 2.0) -> Figure:
    """One row per ``(scene title, sample, panels)``."""
    if not scenes:
        raise ValueError("x4_figure: no scene")
    ncols = max(len(p) for _, _, p in scenes)
    fig, axes = new_figure(ncols * panel_in, len(scenes) * (panel_in + 0.35), nrows=len(scenes), ncols=ncols,
                           squeeze=False)
    for r, (title, sample, panels) in enumerate(scenes):
        for c in range(ncols):
            ax = axes[r][c]
            ax.set_axis_off()
            if c >= len(panels):
                continue
            panel = panels[c]
            ax.imshow(panel.image, extent=(0, CROP_SIZE_PX, CROP_SIZE_PX, 0), interpolation="nearest")
            if len(sample.positives):
                draw_grasps(ax, sample.positives, color="0.6", linewidth=0.4, plate_linewidth=0.6)
            if len(panel.corners):
                draw_grasps(ax, panel.corners[1:], color="tab:orange", linewidth=0.6, plate_linewidth=1.0)
                draw_grasps(ax, panel.corners[:1], color="tab:green" if panel.correct else "tab:red",
                            linewidth=1.4, plate_linewidth=2.4)
            ax.set_xlim(0, CROP_SIZE_PX)
            ax.set_ylim(CROP_SIZE_PX, 0)
            mark = "" if panel.correct is None else (" (correct)" if panel.correct else " (wrong)")
            heading = f"{title}\n{panel.title}" if c == 0 else panel.title
            ax.set_title(f"{heading}{mark}", fontsize=6)
    return fig
