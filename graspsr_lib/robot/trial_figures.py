"""Figures of the robot trials: Fig 2.9 (four methods' multigrasp on one camera image) and a trial strip."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from graspsr_lib.grasp.draw import draw_grasps
from graspsr_lib.grasp.rectangles import grasp_to_corners
from graspsr_lib.common.figures import new_figure
from graspsr_lib.robot import calibration as cal
from graspsr_lib.robot import trials as tr
from graspsr_lib.robot.workspace import build_workspace

DETECTION_COLOR = "tab:orange"
EXECUTED_COLOR = "tab:red"
PLATE_COLOR = "tab:blue"


def trial_observation(config: tr.TrialConfig, object_name: str, repetition: int) -> tuple[np.ndarray, np.ndarray]:
    """The crop ``(360, 360, 3)`` uint8 and depth ``(360, 360)`` m that every method saw in this trial: the
    first steps of :func:`~graspsr_lib.robot.trials.run_trial` replayed with the trial's seed."""
    seed = tr.trial_seed(config.seed, object_name, repetition)
    workspace = build_workspace(config.setup_seed(), config.workspace)
    try:
        rng = np.random.default_rng(seed)
        workspace.arm.rng = np.random.default_rng(int(rng.integers(2**63)))
        workspace.rng = np.random.default_rng(int(rng.integers(2**63)))
        tr.place_object(workspace, object_name, rng)
        frame = workspace.capture_crop()
        return frame.rgb, frame.depth
    finally:
        workspace.close()


def _executed(row: pd.Series) -> np.ndarray:
    grasp = row[["grasp_x_px", "grasp_y_px", "grasp_theta_rad", "grasp_w_px", "grasp_h_px"]].to_numpy(dtype=float)
    return grasp_to_corners(grasp[None]) if np.isfinite(grasp).all() else np.zeros((0, 4, 2))


def fig_2_9(rows: pd.DataFrame, methods: Sequence[tr.GraspMethod], config: tr.TrialConfig, object_name: str = "candy",
            repetition: int = 0, *, k: int = 5, panel_width_in: float = 2.3) -> Figure:
    """One panel per method on the same crop: its top-``k`` detections (thin, orange) and the grasp it
    executed in the trial (thick, red; ``rows`` indexed by method name, from ``run_trials``)."""
    rgb, depth = trial_observation(config, object_name, repetition)
    fig, axes = new_figure(len(methods) * panel_width_in, panel_width_in + 0.35, ncols=len(methods), squeeze=False)
    for ax, method in zip(axes[0], methods):
        detections = method.detect(rgb.copy(), depth.copy(), k=k)
        ax.imshow(rgb)
        ax.set_axis_off()
        draw_grasps(ax, detections.corners, color=DETECTION_COLOR, plate_color=PLATE_COLOR, linewidth=0.7)
        row = rows.loc[method.name]
        draw_grasps(ax, _executed(row), color=EXECUTED_COLOR, plate_color=PLATE_COLOR, linewidth=2.0)
        outcome = "success" if bool(row["success"]) else f"failed: {row['failure']}"
        ax.set_title(f"{method.name}\n{outcome}", fontsize=7)
    return fig


def trial_strip(method: tr.GraspMethod, object_name: str, repetition: int, config: tr.TrialConfig,
                calibration: cal.VisionToRobotMap, *, panel_width_in: float = 2.0) -> Figure:
    """Replay one trial with frames recorded: the crop with the executed grasp, then the crop after closing,
    after lifting and at the end of the hold."""
    recorded = replace(config, record_frames=True)
    workspace = build_workspace(recorded.setup_seed(), recorded.workspace)
    try:
        result = tr.run_trial(workspace, calibration, method, object_name, config=recorded, repetition=repetition,
                              seed=tr.trial_seed(recorded.seed, object_name, repetition))
    finally:
        workspace.close()
    panels = [("seen, grasp detected", result.crop_rgb)]
    panels += list(zip(("closed", "lifted", f"after {recorded.hold_s:g} s hold"), result.frames))
    fig, axes = new_figure(len(panels) * panel_width_in, panel_width_in + 0.3, ncols=len(panels), squeeze=False)
    for i, (ax, (title, image)) in enumerate(zip(axes[0], panels)):
        ax.imshow(image)
        ax.set_axis_off()
        if i == 0 and np.isfinite(result.grasp_px).all():
            draw_grasps(ax, grasp_to_corners(np.asarray(result.grasp_px)[None]), color=EXECUTED_COLOR,
                        plate_color=PLATE_COLOR, linewidth=1.5)
        ax.set_title(title, fontsize=7)
    fig.suptitle(f"{method.name}, {object_name}: {'success' if result.success else result.failure}", fontsize=8)
    return fig
