"""Simulated grasp trials: the protocol's outcomes with scripted grasps, the hold rule, the learned
calibration, determinism, the tables and their interval, bad input."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
import pytest

from graspsr_lib.robot import trials as tr
from graspsr_lib.robot.clutter_trials import clutter_summary, run_clutter_trial
from graspsr_lib.robot.workspace import RobotWorkspace, build_workspace

CONFIG = tr.TrialConfig(repetitions=1, calibration_placements=12, seed=0)
MOVED_CAMERA = replace(CONFIG.workspace, camera_target_mm=(263.0, 25.0))
"""The camera shifted 25 mm along robot x and y after the calibration (the crop window stays where it was)."""


@dataclass
class MaskAxisGrasp:
    """Scripted: the grasp across the principal axis of the object's mask at its centroid, rotated by
    ``rotate_deg``; opening ``width_px`` (default: the mask's extent across the grasp)."""

    rotate_deg: float = 0.0
    width_px: float | None = None
    name: str = "mask axis"

    def propose(self, observation: tr.TrialObservation) -> tr.Detections:
        v, u = np.nonzero(observation.target_mask)
        centre = np.array([u.mean(), v.mean()])
        offsets = np.stack([u - centre[0], v - centre[1]], axis=1)
        major = np.linalg.eigh(offsets.T @ offsets)[1][:, 1]
        theta = math.atan2(-major[1], major[0]) + math.pi / 2 + math.radians(self.rotate_deg)
        closing = np.array([math.cos(theta), -math.sin(theta)])
        width = 2.0 * np.abs(offsets @ closing).max() if self.width_px is None else self.width_px
        return tr.detections_from_grasps(np.array([[*centre, theta % math.pi, width, 12.0]]))


@dataclass
class BlindDetector:
    """A learned-method stand-in that records what it was given and detects nothing."""

    name: str = "blind"
    seen: list | None = None

    def detect(self, rgb: np.ndarray, depth: np.ndarray) -> tr.Detections:
        self.seen = [rgb, depth]
        return tr.NO_DETECTION


@pytest.fixture(scope="module")
def calibration():
    return tr.calibrate_setup(CONFIG)


def _trial(calibration, method, name: str, repetition: int = 0, config: tr.TrialConfig = CONFIG,
           workspace: RobotWorkspace | None = None) -> tr.TrialResult:
    ws = workspace if workspace is not None else build_workspace(config.setup_seed(), config.workspace)
    try:
        return tr.run_trial(ws, calibration, method, name, seed=tr.trial_seed(config.seed, name, repetition),
                            config=config, repetition=repetition)
    finally:
        ws.close()


def test_scripted_grasp_at_a_known_good_pose_succeeds(calibration):
    result = _trial(calibration, MaskAxisGrasp(), "toothbrush")
    assert result.success and result.failure == ""
    assert result.hold_time_s == pytest.approx(CONFIG.hold_s)
    assert result.lift_rise_mm == pytest.approx(CONFIG.lift_mm, abs=5.0)
    assert result.predicted_width_mm == pytest.approx(14.0, abs=6.0)  # the 14 mm handle, seen through the map
    assert result.crop_rgb.shape == (360, 360, 3)


def test_grasp_on_the_object_wider_than_the_gripper_fails(calibration):
    # across the middle of the 116 mm bowl: the open jaws (27.5 mm) close on nothing
    result = _trial(calibration, MaskAxisGrasp(), "styrofoam_bowl")
    assert result.predicted_width_mm > 100.0
    assert not result.success and result.failure == "missed"


def test_good_toothbrush_grasp_rotated_by_90_degrees_fails(calibration):
    result = _trial(calibration, MaskAxisGrasp(rotate_deg=90.0), "toothbrush")
    assert not result.success and result.failure == "missed"


def test_hold_rule_counts_only_holds_of_the_full_time():
    times = np.arange(1, 61) * 0.05  # checks every 50 ms for 3 s
    held = np.full(60, 40.0)
    assert tr.held_duration_s(held, times, 20.0) == pytest.approx(3.0)
    assert tr.hold_failure(True, tr.held_duration_s(held, times, 20.0), 3.0) == ""
    dropped = held.copy()
    dropped[-1] = 0.0  # falls in the last 50 ms
    assert tr.held_duration_s(dropped, times, 20.0) == pytest.approx(2.95)
    assert tr.hold_failure(True, 2.95, 3.0) == "slipped"
    assert tr.hold_failure(False, 0.0, 3.0) == "missed"
    assert tr.held_duration_s(np.zeros(60), times, 20.0) == 0.0


def test_trial_holds_for_the_configured_time(calibration):
    short = replace(CONFIG, hold_s=1.0)
    result = _trial(calibration, MaskAxisGrasp(), "candy", config=short)
    assert result.success and result.hold_time_s == pytest.approx(1.0)


def _moved_workspace(config: tr.TrialConfig) -> RobotWorkspace:
    """The set-up with the camera moved, the crop window left where the calibrated set-up had it."""
    original = build_workspace(config.setup_seed(), config.workspace)
    origin = original.crop_origin_px
    original.close()
    moved = build_workspace(config.setup_seed(), MOVED_CAMERA)
    moved.crop_origin_px = origin
    return moved


def test_moving_the_camera_after_calibration_lowers_success_and_recalibrating_restores_it(calibration):
    objects = ("toothbrush", "candy", "cable", "L-wrench")

    def successes(vision_map, moved: bool) -> int:
        return sum(_trial(vision_map, MaskAxisGrasp(), name, workspace=_moved_workspace(CONFIG) if moved else None)
                   .success for name in objects)

    recalibration_ws = _moved_workspace(CONFIG)
    try:
        recalibrated = tr.learn_calibration(recalibration_ws, n_placements=CONFIG.calibration_placements, seed=1)
    finally:
        recalibration_ws.close()
    before = successes(calibration, moved=False)
    stale = successes(calibration, moved=True)
    after = successes(recalibrated, moved=True)
    assert before == len(objects)
    assert stale <= 1
    assert after >= len(objects) - 1


def test_trials_are_deterministic_by_seed(calibration):
    methods = [MaskAxisGrasp(), tr.RandomMaskGrasp(seed=3)]
    first = tr.run_trials(methods, ["candy", "L-wrench"], CONFIG, progress=False, calibration=calibration)
    again = tr.run_trials(methods, ["candy", "L-wrench"], CONFIG, progress=False, calibration=calibration)
    pd.testing.assert_frame_equal(first.drop(columns="seconds"), again.drop(columns="seconds"))  # wall time varies
    assert list(first["method"]) == ["mask axis"] * 2 + ["random on mask"] * 2
    # every method meets the same object poses; another seed gives others
    assert first["object_x_mm"].iloc[0] == first["object_x_mm"].iloc[2]
    other = tr.run_trials(methods[:1], ["candy"], replace(CONFIG, seed=1), progress=False, calibration=calibration)
    assert other["object_x_mm"].iloc[0] != first["object_x_mm"].iloc[0]


def test_learned_method_sees_only_the_crop_and_no_detection_is_a_failure(calibration):
    blind = BlindDetector()
    result = _trial(calibration, blind, "cable")
    rgb, depth = blind.seen
    assert rgb.shape == (360, 360, 3) and rgb.dtype == np.uint8
    assert depth.shape == (360, 360) and depth.dtype == np.float32
    assert result.failure == "no detection" and not result.success
    assert all(math.isnan(v) for v in result.robot_pose)


def test_oracle_executes_a_verified_grasp(calibration):
    oracle = tr.OracleGrasp(max_verified=4)
    result = _trial(calibration, oracle, "L-wrench")
    assert result.success
    assert 1 <= oracle.verified[-1] <= 4


def test_clutter_stops_after_two_failures_in_a_row(calibration):
    attempts = run_clutter_trial(BlindDetector(), 3, seed=0, config=CONFIG, calibration=calibration)
    assert list(attempts["failure"]) == ["no detection", "no detection"]
    summary = clutter_summary(attempts)
    assert summary.loc[0, "picked"] == 0 and summary.loc[0, "failures_no_detection"] == 2
    assert not summary.loc[0, "cleared"]


@pytest.mark.parametrize("successes, n, expected", [(27, 30, (0.744, 0.965)), (0, 10, (0.0, 0.278)),
                                                     (5, 5, (0.566, 1.0))])
def test_wilson_interval_matches_published_values(successes, n, expected):
    # the score interval without continuity correction (Newcombe 1998, method 3): 27/30 -> [74.4, 96.5]%
    assert tr.wilson_interval(successes, n) == pytest.approx(expected, abs=5e-4)


def test_wilson_interval_is_symmetric_and_rejects_bad_counts():
    low, high = tr.wilson_interval(3, 10)
    assert (1 - high, 1 - low) == pytest.approx(tr.wilson_interval(7, 10))
    with pytest.raises(ValueError, match="successes = 11, n = 10"):
        tr.wilson_interval(11, 10)


def test_success_table_and_failure_breakdown_count_trials():
    trials = pd.DataFrame({"method": ["a"] * 4 + ["b"] * 2,
                           "object": ["candy", "candy", "toothbrush", "toothbrush", "candy", "toothbrush"],
                           "success": [True, False, True, True, False, False],
                           "failure": ["", "missed", "", "", "slipped", "no detection"]})
    table = tr.success_table(trials)
    rows = table.set_index(["method", "object"])
    assert list(table["object"][table["method"] == "a"]) == ["toothbrush", "candy", "average"]
    assert rows.loc[("a", "average"), "success_pct"] == pytest.approx(75.0)
    assert rows.loc[("a", "candy"), "successes"] == 1 and rows.loc[("b", "average"), "n"] == 2
    assert tr.success_matrix(table).loc["average", "b"] == 0.0
    breakdown = tr.failure_breakdown(trials).set_index("method")
    assert breakdown.loc["a", ["success", "missed", "slipped", "n"]].tolist() == [3, 1, 0, 4]
    assert breakdown.loc["b", ["no detection", "slipped", "unreachable"]].tolist() == [1, 1, 0]


def test_bad_input_raises_clear_errors(calibration):
    with pytest.raises(ValueError, match="repetitions = 0; expected at least 1"):
        tr.TrialConfig(repetitions=0)
    with pytest.raises(ValueError, match="object 'spoon': expected one of the novel objects"):
        tr.run_trials([MaskAxisGrasp()], ["spoon"], CONFIG, progress=False, calibration=calibration)
    ws = build_workspace(CONFIG.setup_seed(), CONFIG.workspace)
    try:
        with pytest.raises(ValueError, match="object 'spoon'"):
            tr.run_trial(ws, calibration, MaskAxisGrasp(), "spoon", seed=0)
    finally:
        ws.close()
    with pytest.raises(ValueError, match="calibration_method 'cubic'"):
        tr.TrialConfig(calibration_method="cubic")
