"""What a detector is shown in the robot trials: the mask outside the learned workspace (no arm pixel in any
input), the resampled scale and its pixel bookkeeping, and the trials' audit columns."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pytest

from graspsr_lib.robot import calibration as cal
from graspsr_lib.robot import trials as tr
from graspsr_lib.robot.calibration_map import RobotCalibration
from graspsr_lib.robot.detector_view import TRAINING_MM_PER_PX, DetectorView, detector_input, workspace_mask
from graspsr_lib.robot.workspace import build_workspace
from tests.robot.model_calibration import model_calibration

CONFIG = tr.TrialConfig(repetitions=1, calibration_placements=12, seed=0)
VIEWS = {"native": DetectorView(), "matched scale": DetectorView(mm_per_px=TRAINING_MM_PER_PX)}


def _synthetic_calibration(mm_per_px: float = 1.25) -> RobotCalibration:
    """x = 238 + mm/px (u - 179.5), y = -mm/px (v - 179.5): columns along robot x, rows along -y."""
    coefficients = np.array([[mm_per_px, 0.0, 238.0 - 179.5 * mm_per_px], [0.0, -mm_per_px, 179.5 * mm_per_px]])
    return RobotCalibration(cal.AffineMap(coefficients), "lasso_affine", (150.0, 326.0, -150.0, 150.0), 50)


def test_native_view_is_the_image_inside_the_workspace_and_the_fill_outside():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (360, 360, 3), dtype=np.uint8)
    depth = np.full((360, 360), 0.76, np.float32)
    calibration = _synthetic_calibration()
    shown = detector_input(rgb, depth, calibration, DetectorView(margin_mm=10.0))
    kept = workspace_mask(calibration, (360, 360), 10.0)
    assert shown.scale == 1.0 and kept.any() and not kept.all()
    np.testing.assert_array_equal(shown.shown, kept)
    np.testing.assert_array_equal(shown.rgb[kept], rgb[kept])
    fill = np.rint(np.median(rgb[kept], axis=0)).astype(np.uint8)
    assert (shown.rgb[~kept] == fill).all()
    np.testing.assert_allclose(shown.depth[~kept], 0.76, atol=1e-4)  # the table plane
    # robot x of the kept columns: 150 - 10 .. 326 + 10 mm
    cols = np.flatnonzero(kept.any(axis=0))
    x = calibration(np.c_[cols, np.full(len(cols), 179.5)])[:, 0]
    assert x.min() >= 140.0 - 1e-9 and x.max() <= 336.0 + 1e-9
    # continuous input pixels -> integer-at-centre image pixels: -0.5, sizes kept
    g = np.array([[100.5, 200.5, 0.3, 40.0, 12.0]])
    np.testing.assert_allclose(shown.to_image_px(g), [[100.0, 200.0, 0.3, 40.0, 12.0]])


def test_matched_scale_resamples_about_the_centre_and_pads_with_the_fill():
    calibration = _synthetic_calibration(1.25)
    rgb = np.full((360, 360, 3), 200, np.uint8)
    rgb[140:151, 220:231] = (255, 0, 0)  # a red square centred on image pixel (225, 145)
    shown = detector_input(rgb, np.full((360, 360), 0.76, np.float32), calibration,
                           DetectorView(mm_per_px=1.9, margin_mm=1000.0))
    assert shown.scale == pytest.approx(1.25 / 1.9)
    red = (shown.rgb[..., 0] > 220) & (shown.rgb[..., 1] < 100)
    v, u = np.nonzero(red)
    centre_input = np.array([[u.mean() + 0.5, v.mean() + 0.5, 0.0, 10.0, 10.0]])  # continuous input pixels
    np.testing.assert_allclose(shown.to_image_px(centre_input)[0, :2], [225.0, 145.0], atol=0.6)
    np.testing.assert_allclose(shown.to_input_px(shown.to_image_px(centre_input)), centre_input)
    # the image covers 360 * scale = 237 input pixels: the rest is padding with the fill
    assert not shown.shown[:, :50].any() and shown.shown[180, 180]
    assert (shown.rgb[:, :50] == 200).all()


def test_bad_views_are_refused():
    with pytest.raises(ValueError, match="mm_per_px"):
        DetectorView(mm_per_px=0.0)
    with pytest.raises(ValueError, match="margin_mm"):
        DetectorView(margin_mm=-1.0)
    plain_map = cal.AffineMap(np.eye(2, 3))
    with pytest.raises(ValueError, match="RobotCalibration"):
        detector_input(np.zeros((8, 8, 3), np.uint8), np.zeros((8, 8), np.float32), plain_map, DetectorView())


@dataclass
class DarkestPixel:
    """A learned-method stand-in that aims at the darkest pixel of its input (without the mask: the arm's
    base) and records every input it was given."""

    name: str = "darkest pixel"
    seen: list | None = None

    def detect(self, rgb: np.ndarray, depth: np.ndarray) -> tr.Detections:
        self.seen = (self.seen or []) + [rgb]
        v, u = np.unravel_index(int(np.argmin(rgb.astype(int).sum(axis=2))), rgb.shape[:2])
        return tr.detections_from_grasps(np.array([[u + 0.5, v + 0.5, 0.0, 30.0, 12.0]]))


@pytest.fixture(scope="module")
def calibration() -> RobotCalibration:
    workspace = build_workspace(CONFIG.setup_seed(), CONFIG.workspace)
    try:
        return model_calibration(workspace)
    finally:
        workspace.close()


@pytest.mark.parametrize("view_name", list(VIEWS))
def test_no_detector_input_of_a_trial_shows_the_arm(calibration, view_name):
    config = replace(CONFIG, view=VIEWS[view_name])
    method = DarkestPixel()
    trials = tr.run_trials([method], ["candy", "L-wrench"], config, progress=False, calibration=calibration)
    assert (trials["input_arm_px"] == 0).all()
    assert not trials["grasp_on_arm"].any()
    assert np.allclose(trials["input_mm_per_px"], calibration.mm_per_px(np.array([179.5, 179.5]))
                       if VIEWS[view_name].mm_per_px is None else TRAINING_MM_PER_PX)
    # every input the method saw, checked against the simulator's segmentation
    workspace = build_workspace(config.setup_seed(), config.workspace)
    try:
        frame = workspace.capture_crop()
        arm = workspace.arm.body
        assert (frame.segmentation == arm).sum() > 100  # the crop does show the base ...
        unmasked = detector_input(frame.rgb, frame.depth, calibration, replace(config.view, mask_outside_workspace=False),
                                  segmentation=frame.segmentation)
        assert (unmasked.segmentation == arm).sum() > 100  # ... and so would an unmasked input
        masked = detector_input(frame.rgb, frame.depth, calibration, config.view, segmentation=frame.segmentation)
        assert (masked.segmentation == arm).sum() == 0
    finally:
        workspace.close()
    assert len(method.seen) == 2 and all(s.shape == (360, 360, 3) for s in method.seen)


def test_an_unmasked_native_view_lets_the_darkest_pixel_aim_at_the_base(calibration):
    config = replace(CONFIG, view=DetectorView(mask_outside_workspace=False))
    trials = tr.run_trials([DarkestPixel()], ["candy"], config, progress=False, calibration=calibration)
    assert trials["input_arm_px"].iloc[0] > 100 and bool(trials["grasp_on_arm"].iloc[0])
    assert math.isfinite(trials["robot_x_mm"].iloc[0]) and trials["robot_x_mm"].iloc[0] < 100.0
