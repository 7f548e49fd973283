"""``graspsr detect`` with a calibration: the trials' detector input and grasp frames for a user's image,
and ``graspsr calibrate SAMPLES.csv`` (thesis Section 2.2.5 on the user's own robot).

``detect --calibration MAP`` builds the detector input exactly as a trial does
(:func:`~graspsr_lib.robot.detector_view.detector_input`: centred on the image, masked outside the map's
learned workspace, at the camera's own scale or ``--mm-per-px``), runs the detector on it, maps the grasps
back to the image (:meth:`~graspsr_lib.robot.detector_view.DetectorInput.to_image_px`) and reports them in
the robot frame (:func:`~graspsr_lib.robot.grasp_frames.robot_frame_grasps`); ``--intrinsics`` adds the
camera frame (:func:`~graspsr_lib.robot.grasp_frames.camera_frame_grasps`). The image must be the one the
calibration's pixels refer to (the simulated trials: the 360x360 workspace crop).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from graspsr_lib.grasp.crop import CropWindow
from graspsr_lib.grasp.inference import Detections, detect_in_window
from graspsr_lib.grasp.rectangles import grasp_to_corners
from graspsr_lib.robot import calibration as cal
from graspsr_lib.robot.calibration_map import RobotCalibration, fit_calibration, read_samples
from graspsr_lib.robot.detector_view import DetectorInput, DetectorView, detector_input
from graspsr_lib.robot.grasp_frames import FRAMES, camera_frame_grasps, robot_frame_grasps


def detect_through_view(runner: Any, input_size: int, rgb: np.ndarray, depth: np.ndarray | None,
                        calibration: RobotCalibration, view: DetectorView, *, k: int = 5) -> tuple[Detections, DetectorInput]:
    """The top-``k`` grasps of ``runner`` (a detector or its exported runner, input side ``input_size``) on
    the trials' detector input of an image, in the image's continuous pixels (the JSON's convention), and
    the input."""
    shown = detector_input(rgb, depth if depth is not None else np.zeros(rgb.shape[:2], np.float32), calibration,
                           view)
    size = shown.rgb.shape[0]
    found = detect_in_window(runner, shown.rgb, shown.depth, CropWindow(0, 0, size=size, output_size=input_size), k=k)
    grasps = shown.to_image_px(found.grasps)
    grasps[:, :2] += 0.5  # integer-at-centre -> continuous image pixels
    return Detections(grasp_to_corners(grasps), grasps, found.probability), shown


def grasp_frames(detections: Detections, depth: np.ndarray | None, *, intrinsics: tuple[float, float, float, float] | None,
                 calibration: RobotCalibration | None) -> dict[str, Any]:
    """The JSON entries of the metric frames: ``frames`` (what they mean) and per grasp ``camera`` / ``robot``
    lists aligned with the grasps (absent when not asked for)."""
    centred = np.asarray(detections.grasps, dtype=np.float64).reshape(-1, 5).copy()
    centred[:, :2] -= 0.5  # continuous -> integer at pixel centres (intrinsics and calibration)
    out: dict[str, Any] = {"frames": {"image": FRAMES["image"]}}
    if intrinsics is not None:
        if depth is None:
            raise ValueError("--intrinsics needs the DEPTH image (the camera frame's z comes from it)")
        out["frames"]["camera"] = FRAMES["camera"]
        out["intrinsics"] = dict(zip(("fx", "fy", "cx", "cy"), intrinsics))
        out["camera"] = camera_frame_grasps(centred, depth, intrinsics)
    if calibration is not None:
        out["frames"]["robot"] = FRAMES["robot"]
        out["robot"] = robot_frame_grasps(centred, depth, calibration)
    return out


def run_calibrate(args: argparse.Namespace) -> int:
    """``graspsr calibrate SAMPLES.csv [--method M] [--table-z MM] [--folds K] [--out MAP]``: fit the map,
    write it with its held-out error, print the path and the error."""
    try:
        pixels, robot = read_samples(args.samples)
        if args.method not in cal.METHODS:
            raise ValueError(f"--method {args.method!r}: expected one of {cal.METHODS}")
        calibration = fit_calibration(pixels, robot, method=args.method, table_z_mm=args.table_z, folds=args.folds,
                                      seed=args.seed)
        out = args.out or args.samples.with_name(f"{args.samples.stem}_calibration.json")
        if out.is_dir():
            raise ValueError(f"--out {out} is a folder; expected a file path for the calibration JSON")
        calibration.save(out)
    except (FileNotFoundError, ValueError, OSError) as error:
        print(f"graspsr calibrate: error: {error}", file=sys.stderr)
        return 2
    held = calibration.held_out
    print(out)
    print(f"{calibration.method} from {calibration.n_samples} samples; held-out error ({held.get('folds')}-fold): "
          f"x {held.get('error_x_mm', float('nan')):.3f} mm, y {held.get('error_y_mm', float('nan')):.3f} mm, "
          f"mean Euclidean {held.get('error_mm', float('nan')):.3f} mm")
    return 0
