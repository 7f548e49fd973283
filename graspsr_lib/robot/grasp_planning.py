"""Planning a detected grasp for the 4-axis arm (thesis Section 2.3.2): the grasp height from the depth
image and the robot pose from the learned vision-to-robot map.

**Grasp height.** The thesis's 4-axis arm needs a height the 5-D grasp does not give; it comes from the
image's depth, the same rule for every method (:func:`plan_grasp`): the table plane is fitted to the
depth, heights are read along the jaw line over the finger width, and the fingertips go as low as the
surface under the open fingers allows (1 mm above it, at least 1 mm above the table), but no deeper than
the fingers are long below the object's top.

**Pixels.** Grasps here are in the pixels of the calibration (integer coordinates at pixel centres, as
:mod:`graspsr_lib.robot.camera`); a detector's continuous pixels are converted first
(:mod:`graspsr_lib.robot.detector_view`).

The trials (:mod:`graspsr_lib.robot.trials`) and ``graspsr detect --calibration``
(:mod:`graspsr_lib.robot.grasp_frames`) both plan through :func:`plan_robot_grasp`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from graspsr_lib.robot import calibration as cal
from graspsr_lib.robot.arm import (FINGER_LENGTH_M, FINGER_THICKNESS_M, FINGER_WIDTH_M, MAGICIAN,
                                   TCP_ABOVE_FINGERTIP_M, MagicianSpec, yaw_within_wrist_range)

MIN_TIP_MM = 1.0
"""Lowest fingertip height above the table (mm), as in the calibration's grasps."""
TIP_ABOVE_SURFACE_MM = 1.0
"""Fingertips stop this far above the highest surface under the open fingers (mm)."""
GRIP_DEPTH_MAX_MM = 1000.0 * FINGER_LENGTH_M - 4.0
"""Deepest the fingers reach below the object's top (mm): finger length less a margin to the gripper body."""


# Depth: heights above the table ------------------------------------------------------------------------

def table_plane_depth(depth: np.ndarray, *, iterations: int = 4, inlier_mm: float = 3.0, step: int = 4) -> np.ndarray:
    """Depth (m) of the table plane at every pixel ``(H, W)``, fitted to ``depth`` ``(H, W)`` (0 = hole).

    A plane's inverse depth is affine in the pixel, ``1 / z = a u + b v + c``; fitted by least squares on
    every ``step``-th pixel, then refitted ``iterations`` times on the pixels within ``inlier_mm`` of it
    (the table dominates the workspace crop; objects and the parked arm drop out).
    """
    z = np.asarray(depth, dtype=np.float64)
    if z.ndim != 2:
        raise ValueError(f"table_plane_depth: depth of shape {z.shape}; expected (H, W)")
    v, u = np.mgrid[0:z.shape[0]:step, 0:z.shape[1]:step]
    sample = z[::step, ::step]
    keep = sample > 0
    if keep.sum() < 3:
        raise ValueError("table_plane_depth: fewer than 3 valid depth pixels; expected a view of the table")
    design = np.stack([u[keep], v[keep], np.ones(int(keep.sum()))], axis=1).astype(np.float64)
    target = 1.0 / sample[keep]
    chosen = np.ones(len(target), bool)
    for _ in range(iterations + 1):
        coefficients = np.linalg.lstsq(design[chosen], target[chosen], rcond=None)[0]
        plane = 1.0 / (design @ coefficients)
        chosen = np.abs(plane - 1.0 / target) < inlier_mm / 1000.0
        if chosen.sum() < 3:
            break
    vv, uu = np.mgrid[0:z.shape[0], 0:z.shape[1]]
    return 1.0 / (coefficients[0] * uu + coefficients[1] * vv + coefficients[2])


def heights_above_table_mm(depth: np.ndarray) -> np.ndarray:
    """Height (mm) above the fitted table plane per pixel, float32 ``(H, W)``; holes filled from their
    neighbours, a 3x3 median against the sensor noise."""
    z = np.asarray(depth, dtype=np.float64)
    heights = 1000.0 * (table_plane_depth(z) - z)
    holes = z <= 0
    heights[holes] = 0.0
    heights = heights.astype(np.float32)
    if holes.any():
        filled = cv2.dilate(heights, np.ones((3, 3), np.uint8))
        heights = np.where(holes, filled, heights)
    return cv2.medianBlur(heights, 3)


# Planning --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GraspPlan:
    """A detected grasp made executable: robot pose and what the depth says about it (mm, deg).

    ``x_mm, y_mm, z_mm, r_deg``: the TCP pose at the grasp (``r`` within the wrist's range);
    ``tip_mm``: fingertip height above the table; ``top_mm``: highest surface between the open jaws;
    ``under_mm``: highest surface under the open fingers; ``predicted_width_mm``: the detection's ``w``
    through the map (reported only: the gripper opens fully); ``gap_mm``: the smaller free space between
    an open jaw and the material it will squeeze (negative or NaN: none to squeeze).
    """

    x_mm: float
    y_mm: float
    z_mm: float
    r_deg: float
    tip_mm: float
    top_mm: float
    under_mm: float
    predicted_width_mm: float
    gap_mm: float


def pixel_jacobian(calibration: cal.VisionToRobotMap, centre_px: np.ndarray) -> np.ndarray:
    """``(2, 2)`` mm per pixel of the map at ``centre_px`` (central differences of one pixel)."""
    c = np.asarray(centre_px, dtype=np.float64).reshape(2)
    steps = np.array([[0.5, 0.0], [0.0, 0.5]])
    forward = calibration(c + steps)
    backward = calibration(c - steps)
    return (forward - backward).T


def jaw_profile_mm(heights: np.ndarray, calibration: cal.VisionToRobotMap, centre_px: np.ndarray, x_mm: float,
                   y_mm: float, r_deg: float, reach_mm: float, band_mm: float,
                   step_mm: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Surface height (mm) along the closing line of a robot grasp, the highest over a band ``band_mm`` wide.

    Robot points along the closing direction ``(-sin r, cos r)`` within ``reach_mm`` of ``(x_mm, y_mm)``
    go to crop pixels through the inverse of the map's local Jacobian at ``centre_px``. Returns
    ``s`` ``(S,)`` (mm along the line) and ``profile`` ``(S,)`` (mm; 0 off the crop).
    """
    r = math.radians(r_deg)
    closing = np.array([-math.sin(r), math.cos(r)])
    plate = np.array([math.cos(r), math.sin(r)])
    s = np.arange(-reach_mm, reach_mm + 1e-9, step_mm)
    t = np.linspace(-band_mm / 2, band_mm / 2, max(2, int(round(band_mm / 2.0)) + 1))
    offsets = s[:, None, None] * closing + t[None, :, None] * plate
    inverse = np.linalg.inv(pixel_jacobian(calibration, centre_px))
    base = np.asarray(calibration(np.asarray(centre_px, float).reshape(1, 2))[0])
    target = np.array([x_mm, y_mm]) - base
    pixels = np.asarray(centre_px, float) + (offsets + target) @ inverse.T
    col, row = np.rint(pixels[..., 0]).astype(int), np.rint(pixels[..., 1]).astype(int)
    inside = (row >= 0) & (row < heights.shape[0]) & (col >= 0) & (col < heights.shape[1])
    values = np.zeros(row.shape, np.float64)
    values[inside] = heights[row[inside], col[inside]]
    return s, values.max(axis=1)


def plan_robot_grasp(grasp_px: np.ndarray, heights: np.ndarray, calibration: cal.VisionToRobotMap, *,
                     table_z_mm: float, arm: MagicianSpec = MAGICIAN) -> GraspPlan:
    """The executable form of a grasp ``[x, y, theta, w, h]`` in the calibration's pixels (see the module
    docstring's grasp-height rule); ``heights`` ``(H, W)`` mm from :func:`heights_above_table_mm` of the
    same image; ``table_z_mm``: the table top's height in the robot frame; ``arm``: the gripper and wrist."""
    g = np.asarray(grasp_px, dtype=np.float64).reshape(5)
    mapped = cal.map_grasps(calibration, g[None]).iloc[0]
    x, y = float(mapped["x_mm"]), float(mapped["y_mm"])
    r = yaw_within_wrist_range(x, y, float(mapped["r_deg"]), arm)
    half_open = arm.gripper_max_open_mm / 2.0
    finger = 1000.0 * FINGER_THICKNESS_M
    s, profile = jaw_profile_mm(heights, calibration, g[:2], x, y, r, half_open + finger + 1.0,
                                1000.0 * FINGER_WIDTH_M)
    between = np.abs(s) < half_open
    under_fingers = ~between
    top = float(profile[between].max()) if between.any() else 0.0
    under = float(profile[under_fingers].max())
    tip = max(MIN_TIP_MM, under + TIP_ABOVE_SURFACE_MM, top - GRIP_DEPTH_MAX_MM)
    material = between & (profile > tip + 1.0)
    gap = float(half_open - np.abs(s[material]).max()) if material.any() else math.nan
    z = table_z_mm + tip + 1000.0 * TCP_ABOVE_FINGERTIP_M
    return GraspPlan(x, y, z, r, tip, top, under, float(mapped["w_mm"]), gap)
