"""``graspsr detect``: grasps as JSON in image pixels and an overlay PNG; bad inputs named; foreign checkpoints."""
from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
import torch

from graspsr_lib.grasp.crop import CropWindow
from graspsr_lib.grasp.detector import build_detector, load_checkpoint, save_checkpoint
from graspsr_lib.grasp.inference import multigrasp
from graspsr_lib.runner.cli import main


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Untrained tiny detectors: Ours(224) RGB and Ours(360) RG-D."""
    folder = tmp_path_factory.mktemp("checkpoints")
    torch.manual_seed(0)
    out = {}
    for name, size, channels in (("rgb224", 224, "rgb"), ("rgd360", 360, "rgd")):
        model = build_detector("darknet19", input_size=size, width_mult=0.125, channels=channels)
        with torch.no_grad():
            model.detection.bias.normal_(0.0, 1.0)  # random output-layer biases: anchors of other sizes and probabilities
        save_checkpoint(model, folder / f"{name}.pt")
        out[name] = folder / f"{name}.pt"
    return out


def _image(height: int, width: int, seed: int = 0) -> np.ndarray:
    """uint8 RGB with a bright bar."""
    rgb = (np.random.default_rng(seed).random((height, width, 3)) * 80).astype(np.uint8)
    cv2.rectangle(rgb, (width // 2 - 40, height // 2 - 8), (width // 2 + 40, height // 2 + 8), (240, 220, 90), -1)
    return rgb


def _write_rgb(path: Path, rgb: np.ndarray) -> Path:
    cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]))
    return path


def _detect(*args: str | Path) -> int:
    return main(["detect", *map(str, args)])


def test_detect_writes_grasps_in_image_pixels_and_an_overlay(tmp_path: Path, checkpoints: dict[str, Path],
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    height, width = 400, 500
    rgb = _image(height, width)
    image = _write_rgb(tmp_path / "scene.png", rgb)
    out = tmp_path / "out"
    assert _detect(image, "--checkpoint", checkpoints["rgb224"], "--out-dir", out, "--top-k", "4") == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / "scene_grasps.json"), str(out / "scene_grasps.png")]
    result = json.loads((out / "scene_grasps.json").read_text())
    grasps = result["grasps"]
    assert len(grasps) == 4 and result["detector"].startswith("darknet19 at 224x224 RGB")
    probabilities = [g["probability"] for g in grasps]
    assert probabilities == sorted(probabilities, reverse=True)

    # the same grasps computed by hand: the centred 360 window at (70, 20), resized to 224
    window = CropWindow(left=70, top=20, size=360, output_size=224)
    crop = cv2.resize(rgb[20:380, 70:430], (224, 224), interpolation=cv2.INTER_AREA)
    model = load_checkpoint(checkpoints["rgb224"]).model.eval()
    with torch.no_grad():
        decoded = model.decode(model(torch.from_numpy(crop.transpose(2, 0, 1) / np.float32(255.0))[None]))
    expected = multigrasp(decoded, k=4)[0]
    np.testing.assert_allclose([g["corners"] for g in grasps], window.to_image(expected.corners), atol=2e-3)
    np.testing.assert_allclose(probabilities, expected.probability, rtol=1e-6)
    for g in grasps:
        assert 0.0 <= g["x"] < width and 0.0 <= g["y"] < height
        assert np.allclose(np.mean(g["corners"], axis=0), [g["x"], g["y"]], atol=1e-2)
        assert g["w"] > 0 and g["h"] > 0 and 0.0 <= g["theta_deg"] < 180.0

    overlay = cv2.imread(str(out / "scene_grasps.png"), cv2.IMREAD_UNCHANGED)
    assert overlay.shape == (height, width, 3) and overlay.dtype == np.uint8
    assert (overlay[..., ::-1] != rgb).any(axis=2).sum() > 50  # grasps were drawn
    # the top-1 grasp is drawn last, 3 px thick: its opening edges red, its plates blue (BGR in the file)
    corners = np.array(grasps[0]["corners"])
    for (a, b), bgr in (((0, 1), (0, 0, 255)), ((2, 3), (0, 0, 255)), ((1, 2), (255, 0, 0)), ((3, 0), (255, 0, 0))):
        x, y = np.round((corners[a] + corners[b]) / 2 - 0.5).astype(int)
        if 0 <= x < width and 0 <= y < height:
            assert tuple(overlay[y, x]) == bgr


def test_detect_rgd_with_depth(tmp_path: Path, checkpoints: dict[str, Path]) -> None:
    rgb = _image(480, 640, seed=1)
    image = _write_rgb(tmp_path / "rgbd.png", rgb)
    depth = np.full((480, 640), 1.0, np.float32)
    depth[200:280, 280:360] = 0.9
    tifffile.imwrite(tmp_path / "rgbd_depth.tiff", depth)
    cv2.imwrite(str(tmp_path / "rgbd_depth.png"), (depth * 1000).astype(np.uint16))
    for depth_file in ("rgbd_depth.tiff", "rgbd_depth.png"):
        out = tmp_path / f"out_{Path(depth_file).suffix[1:]}"
        assert _detect(image, tmp_path / depth_file, "--checkpoint", checkpoints["rgd360"], "--out-dir", out) == 0
        result = json.loads((out / "rgbd_grasps.json").read_text())
        assert len(result["grasps"]) == 5 and "RGD" in result["detector"]
    tiff, png = (json.loads((tmp_path / f"out_{f}" / "rgbd_grasps.json").read_text())["grasps"] for f in ("tiff", "png"))
    np.testing.assert_allclose([g["corners"] for g in tiff], [g["corners"] for g in png], atol=1e-3)


def _bad(tmp_path: Path, case: str, checkpoints: dict[str, Path]) -> list[str]:
    """The command line of one bad-input case."""
    rgb = _image(480, 640)
    colour = _write_rgb(tmp_path / "colour.png", rgb)
    ck = ["--checkpoint", str(checkpoints["rgb224"]), "--out-dir", str(tmp_path / "out")]
    if case == "grey":
        cv2.imwrite(str(tmp_path / "grey.png"), rgb[..., 0])
        return [str(tmp_path / "grey.png"), *ck]
    if case == "rgba":
        cv2.imwrite(str(tmp_path / "rgba.png"), np.dstack([rgb, np.full((480, 640), 255, np.uint8)]))
        return [str(tmp_path / "rgba.png"), *ck]
    if case == "16-bit":
        cv2.imwrite(str(tmp_path / "deep.png"), rgb.astype(np.uint16) * 256)
        return [str(tmp_path / "deep.png"), *ck]
    if case == "tiny":
        return [str(_write_rgb(tmp_path / "tiny.png", rgb[:20, :40])), *ck]
    if case == "nan depth":
        depth = np.ones((480, 640), np.float32)
        depth[3, 4] = np.nan
        tifffile.imwrite(tmp_path / "d.tiff", depth)
        return [str(colour), str(tmp_path / "d.tiff"), *ck]
    if case == "depth shape":
        tifffile.imwrite(tmp_path / "d.tiff", np.ones((240, 320), np.float32))
        return [str(colour), str(tmp_path / "d.tiff"), *ck]
    if case == "depth 8-bit":
        cv2.imwrite(str(tmp_path / "d.png"), np.ones((480, 640), np.uint8))
        return [str(colour), str(tmp_path / "d.png"), *ck]
    if case == "rgd without depth":
        return [str(colour), "--checkpoint", str(checkpoints["rgd360"]), "--out-dir", str(tmp_path / "out")]
    if case == "no checkpoint":
        return [str(colour), "--checkpoint", str(tmp_path / "absent.pt")]
    if case == "no image":
        return [str(tmp_path / "absent.png"), *ck]
    if case == "not a checkpoint":
        (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
        return [str(colour), "--checkpoint", str(tmp_path / "junk.pt")]
    raise AssertionError(case)


@pytest.mark.parametrize(("case", "message"), [
    ("grey", r"grey\.png: 1 channel\(s\); expected an RGB image with 3 channels"),
    ("rgba", r"rgba\.png: 4 channel\(s\); expected an RGB image with 3 channels"),
    ("16-bit", r"deep\.png: uint16 pixels; expected an 8-bit RGB image"),
    ("tiny", r"image of 40x20 pixels; expected at least 32 pixels per side \(the detector's stride\)"),
    ("nan depth", r"d\.tiff: 1 NaN or infinite depth values; expected finite depth in metres"),
    ("depth shape", r"d\.tiff: depth of shape \(240, 320\); expected \(480, 640\), the image's \(H, W\)"),
    ("depth 8-bit", r"d\.png: expected a float TIFF in metres or a single-channel 16-bit PNG in millimetres"),
    ("rgd without depth", r"RG-D detector: pass the DEPTH file"),
    ("no checkpoint", r"no detector checkpoint at .*absent\.pt: pass --checkpoint or run `graspsr run 03_cornell"),
    ("no image", r"absent\.png: no image file there"),
    ("not a checkpoint", r"junk\.pt: cannot be read as a grasp-detector checkpoint"),
])
def test_bad_inputs_are_named(tmp_path: Path, checkpoints: dict[str, Path], capsys: pytest.CaptureFixture[str],
                              case: str, message: str) -> None:
    argv = _bad(tmp_path, case, checkpoints)
    assert _detect(*argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("graspsr detect: error: ")
    assert len(re.findall(message, err)) == 1, err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_checkpoint_of_another_backbone_or_layout_is_refused(checkpoints: dict[str, Path]) -> None:
    rgb224 = load_checkpoint(checkpoints["rgb224"]).model.config
    alexnet = build_detector("alexnet", input_size=224, width_mult=0.125).config
    with pytest.raises(ValueError, match=r"rgb224\.pt: checkpoint holds a darknet19 at 224x224 RGB.*expected a "
                                         r"alexnet.*Differs in: backbone 'darknet19' \(expected 'alexnet'\)$"):
        load_checkpoint(checkpoints["rgb224"], expected=alexnet)
    rgd224 = build_detector("darknet19", input_size=224, width_mult=0.125, channels="rgd").config
    with pytest.raises(ValueError, match=r"Differs in: channels 'rgb' \(expected 'rgd'\)$"):
        load_checkpoint(checkpoints["rgb224"], expected=rgd224)
    with pytest.raises(ValueError, match=r"Differs in: input_size \(360, 360\) \(expected \(224, 224\)\); "
                                         r"channels 'rgd' \(expected 'rgb'\)$"):
        load_checkpoint(checkpoints["rgd360"], expected=rgb224)
    assert load_checkpoint(checkpoints["rgb224"], expected=rgb224).model.config == rgb224
