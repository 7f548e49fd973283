"""A calibration for tests that do not test the calibration: the map fitted to pixels of the simulator's
camera model (instant), instead of the automatic placements (minutes on a loaded 2-core machine)."""
from __future__ import annotations

import numpy as np

from graspsr_lib.robot.calibration import CalibrationObject
from graspsr_lib.robot.calibration_map import RobotCalibration, fit_calibration
from graspsr_lib.robot.workspace import RobotWorkspace, sample_workspace_xy, table_points_to_crop


def model_pairs(workspace: RobotWorkspace, n: int = 50, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``(pixels (n, 2), robot_xy (n, 2))``: ``n`` reachable workspace points at the calibration puck's top
    and their crop pixels through the camera model and lens (what ideal placements would give)."""
    rng = np.random.default_rng(seed)
    top = workspace.table_z_mm + CalibrationObject().height_mm
    xy = sample_workspace_xy(rng, n, workspace.table_z_mm + 7.0, workspace.config.arm)
    return table_points_to_crop(workspace, np.c_[xy, np.full(n, top)]), xy


def model_calibration(workspace: RobotWorkspace, n: int = 50, seed: int = 0) -> RobotCalibration:
    """The LASSO affine map of :func:`model_pairs`, with the workspace's table height."""
    return fit_calibration(*model_pairs(workspace, n, seed), table_z_mm=workspace.table_z_mm)
