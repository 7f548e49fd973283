"""Detected grasps in metric frames: the camera's (from the intrinsics and the depth) and the robot's (from
the learned calibration), for ``graspsr detect --intrinsics/--calibration`` and the simulated trials.

**Pixels** in: ``[x, y, theta, w, h]`` in the image's pixels with integer coordinates at pixel centres (the
convention of OpenCV intrinsics and of the calibration), ``theta`` in radians anticlockwise as displayed,
the opening ``w`` along ``(cos theta, -sin theta)``.

**Camera frame** (:func:`camera_frame_grasps`): OpenCV's, metres, origin at the camera centre, x right, y
down, z along the optical axis; the grasp centre is the surface point under the grasp centre (depth: the
median of the valid depth within 2 px of it, along the optical axis as a RealSense reports it; Cornell's
``d.tiff`` holds ranges instead), the approach is along the optical axis ``(0, 0, 1)``, the closing axis
lies in the image plane, and the opening and plate lengths are in millimetres at that depth.

**Robot frame** (:func:`robot_frame_grasps`): the calibration's, millimetres: ``x_mm``, ``y_mm`` through
the learned map; ``r_deg`` the gripper yaw (at 0 the jaws close along robot y, within the simulated
Dobot Magician's wrist range); ``z_mm`` the tool-centre height of the grasp from the depth by the trials'
rule (:mod:`graspsr_lib.robot.grasp_planning`, needs the table height in the calibration file);
``opening_mm`` the detected opening through the map (the trials open the gripper fully, the thesis's
known ``w``). The trials execute exactly :func:`~graspsr_lib.robot.grasp_planning.plan_robot_grasp`'s pose.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from graspsr_lib.robot import calibration as cal
from graspsr_lib.robot.arm import MAGICIAN, MagicianSpec, yaw_within_wrist_range
from graspsr_lib.robot.calibration_map import RobotCalibration
from graspsr_lib.robot.grasp_planning import heights_above_table_mm, plan_robot_grasp

DEPTH_WINDOW_PX = 2
FRAMES: dict[str, str] = {
    "image": "grasps' x, y: continuous image pixels (pixel i covers [i, i + 1)), x right, y down; theta_deg "
             "anticlockwise as displayed; w (opening) and h (plate) in pixels",
    "camera": "OpenCV camera frame, metres: origin at the camera centre, x right, y down, z along the optical "
              "axis; centre_m is the surface point under the grasp centre (median valid depth within 2 px); "
              "approach along the optical axis (0, 0, 1); closing_axis is the unit direction in which the jaws "
              "close; rotation_deg is its angle from the camera x axis towards y (about the optical axis); "
              "width_mm, plate_mm at that depth; intrinsics with integer pixel coordinates at pixel centres",
    "robot": "the calibration's robot frame, millimetres: x_mm, y_mm by the learned map; r_deg the gripper yaw "
             "(0: jaws close along robot y; within the Dobot Magician's wrist range); z_mm the tool-centre "
             "height of the grasp from the depth (null without depth or the table height); opening_mm the "
             "detected opening through the map (the trials open the gripper fully)",
}


def parse_intrinsics(text: str) -> tuple[float, float, float, float]:
    """``"fx,fy,cx,cy"`` (pixels) -> four floats; ``ValueError`` naming ``--intrinsics`` otherwise."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) for v in values) or values[0] <= 0 or values[1] <= 0:
        raise ValueError(f"--intrinsics {text!r}: expected fx,fy,cx,cy in pixels (four numbers, fx and fy > 0), "
                         "e.g. 617,617,319.5,239.5")
    return values  # type: ignore[return-value]


def depth_at(depth: np.ndarray, u: float, v: float, window_px: int = DEPTH_WINDOW_PX) -> float:
    """Median of the valid (> 0, finite) depth within ``window_px`` of pixel ``(u, v)`` (integer = centre),
    metres; NaN when there is none."""
    height, width = depth.shape
    col, row = int(round(u)), int(round(v))
    patch = depth[max(0, row - window_px):min(height, row + window_px + 1),
                  max(0, col - window_px):min(width, col + window_px + 1)]
    valid = patch[np.isfinite(patch) & (patch > 0)]
    return float(np.median(valid)) if valid.size else math.nan


def camera_frame_grasps(grasps_px: np.ndarray, depth: np.ndarray,
                        intrinsics: tuple[float, float, float, float]) -> list[dict[str, Any] | None]:
    """Each grasp ``(K, 5)`` in the camera frame (module docstring); ``None`` where the depth has no value."""
    fx, fy, cx, cy = intrinsics
    out: list[dict[str, Any] | None] = []
    for x, y, theta, w, h in np.asarray(grasps_px, dtype=np.float64).reshape(-1, 5):
        z = depth_at(depth, x, y)
        if not math.isfinite(z):
            out.append(None)
            continue
        opening = np.array([math.cos(theta) / fx, -math.sin(theta) / fy])  # metres per pixel step at z = 1
        plate = np.array([math.sin(theta) / fx, math.cos(theta) / fy])
        closing = opening / np.linalg.norm(opening)
        out.append({"centre_m": [(x - cx) * z / fx, (y - cy) * z / fy, z], "approach": [0.0, 0.0, 1.0],
                    "closing_axis": [float(closing[0]), float(closing[1]), 0.0],
                    "rotation_deg": math.degrees(math.atan2(closing[1], closing[0])),
                    "width_mm": 1000.0 * w * z * float(np.linalg.norm(opening)),
                    "plate_mm": 1000.0 * h * z * float(np.linalg.norm(plate))})
    return out


def robot_frame_grasps(grasps_px: np.ndarray, depth: np.ndarray | None, calibration: RobotCalibration, *,
                       arm: MagicianSpec = MAGICIAN) -> list[dict[str, Any]]:
    """Each grasp ``(K, 5)`` in the robot frame (module docstring): with depth and the calibration's table
    height, the trials' plan (:func:`~graspsr_lib.robot.grasp_planning.plan_robot_grasp`); otherwise
    ``x_mm``, ``y_mm``, ``r_deg`` and ``opening_mm`` through the map with ``z_mm`` null."""
    grasps = np.asarray(grasps_px, dtype=np.float64).reshape(-1, 5)
    if not len(grasps):
        return []
    if depth is not None and calibration.table_z_mm is not None and (np.asarray(depth) > 0).sum() >= 3:
        heights = heights_above_table_mm(depth)
        plans = [plan_robot_grasp(g, heights, calibration, table_z_mm=calibration.table_z_mm, arm=arm) for g in grasps]
        return [{"x_mm": q.x_mm, "y_mm": q.y_mm, "z_mm": q.z_mm, "r_deg": q.r_deg, "opening_mm": q.predicted_width_mm,
                 "fingertip_above_table_mm": q.tip_mm, "in_learned_workspace": bool(
                     calibration.workspace_contains(np.array([[q.x_mm, q.y_mm]]))[0])} for q in plans]
    mapped = cal.map_grasps(calibration, grasps)
    return [{"x_mm": float(m.x_mm), "y_mm": float(m.y_mm), "z_mm": None,
             "r_deg": yaw_within_wrist_range(float(m.x_mm), float(m.y_mm), float(m.r_deg), arm),
             "opening_mm": float(m.w_mm), "fingertip_above_table_mm": None,
             "in_learned_workspace": bool(calibration.workspace_contains(np.array([[m.x_mm, m.y_mm]]))[0])}
            for m in mapped.itertuples()]
