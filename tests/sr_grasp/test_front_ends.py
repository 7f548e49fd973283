"""Front ends, the robot check's reduced camera, 04's settings and the low-resolution detector's spec."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.detector_setup import TRAINING_NOTEBOOK, DetectorSetup
from graspsr_lib.runner.profiles import notebook_parameters
from graspsr_lib.sr.embsr import bicubic_upscale
from graspsr_lib.sr.evaluation import SRMethod
from graspsr_lib.sr_grasp import detectors as dt
from graspsr_lib.sr_grasp import front_ends as fe
from graspsr_lib.sr_grasp import photo_sr
from graspsr_lib.sr_grasp.robot_check import ReducedCameraMethod, robot_summary


def test_bicubic_front_end_and_shape_check() -> None:
    lr = np.random.default_rng(0).integers(0, 256, (90, 90, 3), dtype=np.uint8)
    np.testing.assert_array_equal(fe.bicubic_front_end(4).restore(lr), bicubic_upscale(lr, 4))
    wrong = fe.FrontEnd(SRMethod("Half", 4, lambda x: x), fe.RENDERED)
    with pytest.raises(ValueError, match=r"Half \(rendered scenes\) made"):
        wrong.restore(lr)
    assert fe.cost_ms_per_frame(fe.bicubic_front_end(2), 180, repeats=1) > 0


class _Seen:
    name = "probe"

    def __init__(self) -> None:
        self.shapes: list[tuple[int, ...]] = []

    def detect(self, rgb: np.ndarray, depth: np.ndarray):
        self.shapes.append(rgb.shape)
        return rgb


def test_reduced_camera_restores_to_the_detector_input() -> None:
    probe = _Seen()
    method = ReducedCameraMethod(probe, fe.bicubic_front_end(4), "x4 + bicubic")  # type: ignore[arg-type]
    crop = np.random.default_rng(1).integers(0, 256, (360, 360, 3), dtype=np.uint8)
    out = method.detect(crop, np.zeros((360, 360), np.float32))
    assert probe.shapes == [(360, 360, 3)] and not np.array_equal(out, crop)  # detail lost at 90 px
    with pytest.raises(ValueError, match="expected x4"):
        ReducedCameraMethod(probe, fe.bicubic_front_end(2), "x2")  # type: ignore[arg-type]


def test_robot_summary_difference_and_overlap() -> None:
    success = pd.DataFrame([{"method": m, "object": "average", "successes": k, "n": 10, "success_pct": 10.0 * k,
                             "ci_low_pct": 10.0 * k - 20, "ci_high_pct": 10.0 * k + 20} for m, k in (("a", 2), ("b", 8))])
    summary = robot_summary(success, "a").set_index("method")
    assert summary.loc["b", "minus_a_points"] == pytest.approx(60.0)
    assert not summary.loc["b", "intervals_overlap_reference"] and summary.loc["a", "intervals_overlap_reference"]
    with pytest.raises(ValueError, match="no method 'z'"):
        robot_summary(success, "z")


def test_settings_of_04_come_from_its_parameters() -> None:
    parameters = notebook_parameters(photo_sr.SR_NOTEBOOK, "smoke")
    settings = photo_sr.settings_from_parameters(parameters)
    assert (settings.sr_blocks, settings.sr_width, settings.iterations, settings.patch) == (
        parameters["sr_blocks"], parameters["sr_width"], parameters["iterations"], parameters["patch"])
    assert settings.validation_images == parameters["n_validation_images"]
    with pytest.raises(KeyError, match="missing \\['sr_blocks'\\]"):
        photo_sr.settings_from_parameters({k: v for k, v in parameters.items() if k != "sr_blocks"})


def test_lowres_detector_is_ours360_at_the_camera_size() -> None:
    setup = DetectorSetup.from_parameters(notebook_parameters(TRAINING_NOTEBOOK, "smoke"))
    ours = setup.transfer_spec(ex.OURS_360)
    for scale, side in ((2, 180), (4, 90)):
        spec = dt.lowres_spec(setup, scale)
        assert spec.input_size == side
        assert (spec.backbone, spec.offset, spec.channels, spec.width_mult) == (
            ours.backbone, ours.offset, ours.channels, ours.width_mult)
    with pytest.raises(ValueError, match="expected 2 or 4"):
        dt.lowres_spec(setup, 3)


def test_lowres_epochs_change_only_the_epochs() -> None:
    setup = DetectorSetup.from_parameters(notebook_parameters(TRAINING_NOTEBOOK, "smoke"))
    longer = dt.with_epochs(setup.config, 40)
    assert longer.epochs == 40 and setup.config.epochs != 40
    assert {k: v for k, v in longer.as_dict().items() if k != "epochs"} == {
        k: v for k, v in setup.config.as_dict().items() if k != "epochs"}
    assert dt.with_epochs(setup.config, 0) is setup.config
    with pytest.raises(ValueError, match="expected >= 0"):
        dt.with_epochs(setup.config, -1)


def test_dry_run_photographs_fit_every_profile() -> None:
    """The paper profile asks 04 for 10 evaluation images; a dry run takes 04's one-image dry-run data instead."""
    data = photo_sr.photo_data(notebook_parameters(photo_sr.SR_NOTEBOOK, "paper"), None, dry_run=True)
    assert len(data.train.images) == 1 and len(data.evaluation.images) == 1 and data.cropped
    small = photo_sr.dry_run_settings(photo_sr.settings_from_parameters(notebook_parameters(photo_sr.SR_NOTEBOOK,
                                                                                            "paper")))
    assert (small.sr_blocks, small.sr_width, small.iterations) == (1, 8, 1)
