"""``graspsr calibrate`` and ``graspsr detect --intrinsics/--calibration``: the map file with its held-out
error, the camera frame, and robot coordinates equal to what a simulated trial executes."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import tifffile
import torch

from graspsr_lib.grasp.detector import build_detector, save_checkpoint
from graspsr_lib.grasp.inference import CropDetector
from graspsr_lib.robot import trials as tr
from graspsr_lib.robot.calibration_map import fit_calibration, load_calibration
from graspsr_lib.robot.detector_view import TRAINING_MM_PER_PX, DetectorView
from graspsr_lib.robot.grasp_frames import camera_frame_grasps
from graspsr_lib.robot.workspace import build_workspace
from graspsr_lib.runner.cli import main
from tests.robot.model_calibration import model_pairs

CONFIG = tr.TrialConfig(repetitions=1, calibration_placements=12, seed=0)


@pytest.fixture(scope="module")
def samples(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float]:
    """A SAMPLES.csv of (pixel, robot) pairs of the simulated set-up, and its table height (robot mm)."""
    workspace = build_workspace(CONFIG.setup_seed(), CONFIG.workspace)
    try:
        pixels, robot = model_pairs(workspace, n=40)
        table_z = workspace.table_z_mm
    finally:
        workspace.close()
    path = tmp_path_factory.mktemp("calibration") / "samples.csv"
    pd.DataFrame({"u_px": pixels[:, 0], "v_px": pixels[:, 1], "x_mm": robot[:, 0], "y_mm": robot[:, 1]}).to_csv(
        path, index=False)
    return path, table_z


def test_calibrate_writes_the_lasso_map_with_its_held_out_error(samples, capsys):
    path, table_z = samples
    assert main(["calibrate", str(path), "--table-z", str(table_z)]) == 0
    out = path.with_name("samples_calibration.json")
    assert str(out) in capsys.readouterr().out
    record = json.loads(out.read_text())
    assert record["method"] == "lasso_affine" and record["n_samples"] == 40 and record["table_z_mm"] == table_z
    assert set(record["frames"]) >= {"pixels", "robot"}
    loaded = load_calibration(out)
    table = pd.read_csv(path)
    direct = fit_calibration(table[["u_px", "v_px"]].to_numpy(), table[["x_mm", "y_mm"]].to_numpy(),
                             table_z_mm=table_z)
    probe = np.array([[10.0, 20.0], [300.0, 200.0]])
    np.testing.assert_allclose(loaded(probe), direct(probe), atol=1e-9)
    held = record["held_out"]
    assert held["folds"] == 5 and 0.0 < held["error_mm"] < 1.0  # camera-model pixels: only the affine misfit


def test_calibrate_refuses_bad_samples(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    assert main(["calibrate", str(bad)]) == 2
    assert "bad.csv" in capsys.readouterr().err
    few = tmp_path / "few.csv"
    few.write_text("u_px,v_px,x_mm,y_mm\n1,2,3,4\n5,6,7,8\n")
    assert main(["calibrate", str(few)]) == 2
    assert "at least 3" in capsys.readouterr().err


def test_camera_frame_of_a_grasp_on_a_flat_table():
    depth = np.full((100, 120), 0.8, np.float32)
    found = camera_frame_grasps(np.array([[70.0, 40.0, 0.0, 30.0, 10.0]]), depth, (600.0, 600.0, 59.5, 49.5))[0]
    np.testing.assert_allclose(found["centre_m"], [(70 - 59.5) * 0.8 / 600, (40 - 49.5) * 0.8 / 600, 0.8])
    assert found["approach"] == [0.0, 0.0, 1.0] and found["closing_axis"] == [1.0, 0.0, 0.0]
    assert found["width_mm"] == pytest.approx(30 * 0.8 / 600 * 1000)
    assert camera_frame_grasps(np.array([[5.0, 5.0, 0.0, 1.0, 1.0]]), np.zeros((10, 10)), (1, 1, 0, 0)) == [None]


@pytest.fixture(scope="module")
def tiny_detector(tmp_path_factory: pytest.TempPathFactory):
    torch.manual_seed(0)
    model = build_detector("darknet19", input_size=360, width_mult=0.125, channels="rgb")
    with torch.no_grad():
        model.detection.bias.normal_(0.0, 1.0)
    path = tmp_path_factory.mktemp("detector") / "tiny.pt"
    save_checkpoint(model, path)
    return model.eval(), path


@pytest.mark.parametrize("mm_per_px", [None, TRAINING_MM_PER_PX])
def test_detect_robot_coordinates_are_what_the_trial_executes(samples, tiny_detector, tmp_path, mm_per_px):
    path, table_z = samples
    map_path = tmp_path / "map.json"
    assert main(["calibrate", str(path), "--table-z", str(table_z), "--out", str(map_path)]) == 0
    calibration = load_calibration(map_path)
    model, checkpoint = tiny_detector
    config = replace(CONFIG, view=DetectorView(mm_per_px=mm_per_px))
    workspace = build_workspace(config.setup_seed(), config.workspace)
    try:
        result = tr.run_trial(workspace, calibration, CropDetector(model, "tiny"), "toothbrush", config=config,
                              seed=tr.trial_seed(0, "toothbrush", 0))
    finally:
        workspace.close()
    rgb_path = tmp_path / "crop.png"
    cv2.imwrite(str(rgb_path), np.ascontiguousarray(result.crop_rgb[..., ::-1]))
    tifffile.imwrite(tmp_path / "crop.tiff", result.crop_depth)
    args = ["detect", str(rgb_path), str(tmp_path / "crop.tiff"), "--checkpoint", str(checkpoint), "--calibration",
            str(map_path), "--intrinsics", "617,617,179.5,179.5", "--backend", "torch", "--out-dir", str(tmp_path)]
    if mm_per_px is not None:
        args += ["--mm-per-px", str(mm_per_px)]
    assert main(args) == 0
    record = json.loads((tmp_path / "crop_grasps.json").read_text())
    assert set(record["frames"]) == {"image", "camera", "robot"}
    robot = record["robot"][0]
    np.testing.assert_allclose([robot["x_mm"], robot["y_mm"], robot["z_mm"], robot["r_deg"]], result.robot_pose,
                               atol=1e-6)
    assert robot["opening_mm"] == pytest.approx(result.predicted_width_mm, abs=1e-6)
    assert record["grasps"][0]["probability"] == pytest.approx(result.grasp_probability, abs=1e-6)
    camera = record["camera"][0]
    assert camera is None or 0.6 < camera["centre_m"][2] < 0.8


def test_detect_refuses_intrinsics_without_depth_and_scale_without_calibration(tiny_detector, tmp_path, capsys):
    _, checkpoint = tiny_detector
    rgb_path = tmp_path / "image.png"
    cv2.imwrite(str(rgb_path), np.zeros((64, 64, 3), np.uint8))
    assert main(["detect", str(rgb_path), "--checkpoint", str(checkpoint), "--intrinsics", "600,600,31.5,31.5"]) == 2
    assert "DEPTH" in capsys.readouterr().err
    assert main(["detect", str(rgb_path), "--checkpoint", str(checkpoint), "--mm-per-px", "1.9"]) == 2
    assert "--calibration" in capsys.readouterr().err
    depth = tmp_path / "depth.tiff"
    tifffile.imwrite(depth, np.ones((64, 64), np.float32))
    assert main(["detect", str(rgb_path), str(depth), "--checkpoint", str(checkpoint), "--intrinsics", "1,2,3"]) == 2
    assert "fx,fy,cx,cy" in capsys.readouterr().err
