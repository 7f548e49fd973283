"""Figures of the robot trials: Fig 2.9 (four methods' multigrasp on one detector input) and a trial strip
seen by the side camera (:mod:`graspsr_lib.robot.side_camera`).

Both show what a method was given: the detector input (:mod:`graspsr_lib.robot.detector_view`), masked
outside the learned workspace, so no part of the robot is in view. Grasps are drawn in the input's
continuous pixels, shifted by half a pixel to matplotlib's pixel-centre coordinates.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from graspsr_lib.common.figures import new_figure
from graspsr_lib.grasp.draw import draw_grasps
from graspsr_lib.grasp.rectangles import grasp_to_corners
from graspsr_lib.robot import trials as tr
from graspsr_lib.robot.calibration_map import RobotCalibration
from graspsr_lib.robot.detector_view import DetectorInput, detector_input
from graspsr_lib.robot.workspace import build_workspace

DETECTION_COLOR = "tab:orange"
EXECUTED_COLOR = "tab:red"
PLATE_COLOR = "tab:blue"
TITLE_PAD_PT = 8.0
GRASP_COLUMNS = ["grasp_x_px", "grasp_y_px", "grasp_theta_rad", "grasp_w_px", "grasp_h_px"]


def trial_observation(config: tr.TrialConfig, calibration: RobotCalibration, object_name: str,
                      repetition: int) -> DetectorInput:
    """The detector input every learned method got in this trial: the first steps of
    :func:`~graspsr_lib.robot.trials.run_trial` replayed with the trial's seed, then ``config.view``."""
    seed = tr.trial_seed(config.seed, object_name, repetition)
    workspace = build_workspace(config.setup_seed(), config.workspace)
    try:
        rng = np.random.default_rng(seed)
        workspace.arm.rng = np.random.default_rng(int(rng.integers(2**63)))
        workspace.rng = np.random.default_rng(int(rng.integers(2**63)))
        tr.place_object(workspace, object_name, rng)
        frame = workspace.capture_crop()
        return detector_input(frame.rgb, frame.depth, calibration, config.view, segmentation=frame.segmentation)
    finally:
        workspace.close()


def executed_in_input(row: pd.Series, view: DetectorInput) -> np.ndarray:
    """The executed grasp of a trials row (crop pixels) in the input's pixels, ``(1, 5)`` or ``(0, 5)``."""
    grasp = row[GRASP_COLUMNS].to_numpy(dtype=float)
    return view.to_input_px(grasp[None]) if np.isfinite(grasp).all() else np.zeros((0, 5))


def _display(corners: np.ndarray) -> np.ndarray:
    return np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2) - 0.5


def zoom_window(grasps: Sequence[np.ndarray], size: int, *, pad_px: float = 25.0, min_px: float = 120.0) -> tuple:
    """A square ``(x0, x1, y0, y1)`` around every grasp ``(K, 5)`` of ``grasps`` (input pixels), padded,
    at least ``min_px`` wide, inside ``[0, size]``."""
    corners = [grasp_to_corners(g).reshape(-1, 2) for g in grasps if len(g)]
    if not corners:
        return (-0.5, size - 0.5, size - 0.5, -0.5)
    points = np.concatenate(corners)
    low, high = points.min(axis=0) - pad_px, points.max(axis=0) + pad_px
    side = float(min(size, max(min_px, *(high - low))))
    centre = np.clip((low + high) / 2, side / 2, size - side / 2)
    x0, y0 = centre - side / 2
    return (x0 - 0.5, x0 + side - 0.5, y0 + side - 0.5, y0 - 0.5)


def fig_2_9(rows: pd.DataFrame, methods: Sequence[tr.GraspMethod], config: tr.TrialConfig,
            calibration: RobotCalibration, object_name: str = "candy", repetition: int = 0, *, k: int = 5,
            panel_width_in: float = 2.4) -> Figure:
    """One panel per method on the same detector input: its top-``k`` detections (thin, orange, numbered
    with their probabilities) and the grasp it executed in the trial (thick, red; ``rows`` indexed by method
    name, from ``run_trials``), all panels zoomed to the same window around the grasps."""
    view = trial_observation(config, calibration, object_name, repetition)
    size = view.rgb.shape[0]
    found = {m.name: m.detect(view.rgb.copy(), view.depth.copy(), k=k) for m in methods}
    executed = {m.name: executed_in_input(rows.loc[m.name], view) for m in methods}
    window = zoom_window([*(f.grasps for f in found.values()), *executed.values()], size)
    fig, axes = new_figure(len(methods) * panel_width_in, panel_width_in + 0.7, ncols=len(methods), squeeze=False)
    for ax, method in zip(axes[0], methods):
        detections, row = found[method.name], rows.loc[method.name]
        ax.imshow(view.rgb)
        ax.set_axis_off()
        draw_grasps(ax, _display(detections.corners), color=DETECTION_COLOR, plate_color=PLATE_COLOR, linewidth=0.7)
        for rank, (grasp, probability) in enumerate(zip(detections.grasps, detections.probability), start=1):
            ax.annotate(f"{rank}: {probability:.2f}", (grasp[0] - 0.5, grasp[1] - 0.5), fontsize=5,
                        color="black", xytext=(3, 3), textcoords="offset points", annotation_clip=True,
                        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.75})
        if len(executed[method.name]):
            draw_grasps(ax, _display(grasp_to_corners(executed[method.name])), color=EXECUTED_COLOR,
                        plate_color=PLATE_COLOR, linewidth=2.0)
        ax.set_xlim(window[0], window[1])
        ax.set_ylim(window[2], window[3])
        outcome = "success" if bool(row["success"]) else f"failed: {row['failure']}"
        probability = row.get("grasp_probability", np.nan)
        executed_text = f"executed p = {probability:.2f}" if np.isfinite(probability) else "nothing executed"
        ax.set_title(f"{method.name}\n{executed_text}, {outcome}", fontsize=7, pad=TITLE_PAD_PT)
    return fig


def trial_strip(method: tr.GraspMethod, object_name: str, repetition: int, config: tr.TrialConfig,
                calibration: RobotCalibration, *, panel_width_in: float = 2.0) -> Figure:
    """Replay one trial with frames recorded: the detector input with the executed grasp, then the side
    camera at the approach, after closing, after lifting and at the end of the hold."""
    recorded = replace(config, record_frames=True)
    workspace = build_workspace(recorded.setup_seed(), recorded.workspace)
    try:
        result = tr.run_trial(workspace, calibration, method, object_name, config=recorded, repetition=repetition,
                              seed=tr.trial_seed(recorded.seed, object_name, repetition))
    finally:
        workspace.close()
    # the input's geometry (scale and anchor) depends on the crop's shape and the calibration only
    view = detector_input(result.crop_rgb, np.zeros(result.crop_rgb.shape[:2], np.float32), calibration,
                          recorded.view)
    stages = {"approach": "approach (open, at the grasp)", "closed": "closed", "lifted": "lifted",
              "held": f"after the {recorded.hold_s:g} s hold"}
    panels = [("detector input, executed grasp", result.input_rgb)]
    panels += [(stages[s], image) for s, image in zip(tr.FRAME_STAGES, result.frames)]
    fig, axes = new_figure(len(panels) * panel_width_in, panel_width_in * 0.75 + 0.6, ncols=len(panels),
                           squeeze=False)
    for i, (ax, (title, image)) in enumerate(zip(axes[0], panels)):
        ax.imshow(image)
        ax.set_axis_off()
        if i == 0 and np.isfinite(result.grasp_px).all():
            draw_grasps(ax, _display(grasp_to_corners(view.to_input_px(np.asarray(result.grasp_px)[None]))),
                        color=EXECUTED_COLOR, plate_color=PLATE_COLOR, linewidth=1.5)
        ax.set_title(title, fontsize=7, pad=TITLE_PAD_PT / 2)
    fig.suptitle(f"{method.name}, {object_name}: {'success' if result.success else result.failure} "
                 f"(held {result.hold_time_s:.1f} s)", fontsize=8)
    return fig
