"""``graspsr detect``: grasps as JSON in image pixels and an overlay PNG; bad inputs named; foreign checkpoints."""
from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile
import torch

from graspsr_lib.common.cache import make_key
from graspsr_lib.grasp.crop import CropWindow
from graspsr_lib.grasp.detect import (
    CACHE_KEY_ENTRY,
    REGENERATE_COMMAND,
    SEARCH_NOTE,
    default_checkpoint,
    load_committed_detector,
)
from graspsr_lib.grasp.detector import build_detector, load_checkpoint, save_checkpoint
from graspsr_lib.grasp.inference import multigrasp
from graspsr_lib.runner.cli import main


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Untrained tiny detectors: Ours(224) RGB and Ours(360) RG-D, with a cache key of the current code."""
    folder = tmp_path_factory.mktemp("checkpoints")
    torch.manual_seed(0)
    out = {}
    for name, size, channels in (("rgb224", 224, "rgb"), ("rgd360", 360, "rgd")):
        model = build_detector("darknet19", input_size=size, width_mult=0.125, channels=channels)
        with torch.no_grad():
            model.detection.bias.normal_(0.0, 1.0)  # random output-layer biases: anchors of other sizes and probabilities
        key = make_key("detector", entries=["graspsr_lib.grasp.training"], config={"test": name})  # current code
        save_checkpoint(model, folder / f"{name}.pt", extra={CACHE_KEY_ENTRY: key.as_record()})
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
    if case == "checkpoint folder":
        (tmp_path / "models").mkdir()
        return [str(colour), "--checkpoint", str(tmp_path / "models"), "--out-dir", str(tmp_path / "out")]
    if case in ("out-dir file", "out-dir under a file"):
        (tmp_path / "taken.txt").write_text("a file")
        where = tmp_path / "taken.txt" if case == "out-dir file" else tmp_path / "taken.txt" / "out"
        return [str(colour), "--checkpoint", str(checkpoints["rgb224"]), "--out-dir", str(where)]
    if case == "empty depth":
        (tmp_path / "empty.tiff").write_bytes(b"")
        return [str(colour), str(tmp_path / "empty.tiff"), *ck]
    if case == "corrupt depth":
        (tmp_path / "corrupt.tiff").write_bytes(b"not a TIFF, a text file named like one")
        return [str(colour), str(tmp_path / "corrupt.tiff"), *ck]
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
    ("no checkpoint", r"no detector checkpoint at .*absent\.pt: pass --checkpoint with a \.pt file or run "
                      r"`graspsr run 03_cornell_grasp_detection --profile default` first"),
    ("checkpoint folder", r"--checkpoint .*models is a folder; expected a detector checkpoint \.pt file"),
    ("out-dir file", r"--out-dir .*taken\.txt is a file; expected a folder \(created when missing\)"),
    ("out-dir under a file", r"--out-dir .*taken\.txt/out: cannot create the folder \(.*\); expected a writable"),
    ("empty depth", r"empty\.tiff: empty depth file \(0 bytes\); expected a float TIFF in metres"),
    ("corrupt depth", r"corrupt\.tiff: not a readable TIFF \(.*\); expected a float TIFF depth in metres"),
    ("no image", r"absent\.png: no image file there"),
    ("not a checkpoint", r"junk\.pt: not a readable checkpoint .*expected a graspsr 'grasp_detector' checkpoint"),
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


def _with_key(source: Path, target: Path, record: dict | None) -> Path:
    """A copy of the checkpoint ``source`` whose ``extra`` records the cache key ``record`` (none: no key)."""
    loaded = load_checkpoint(source)
    extra = {name: value for name, value in loaded.extra.items() if name != CACHE_KEY_ENTRY}
    extra.update({CACHE_KEY_ENTRY: record} if record is not None else {})
    save_checkpoint(loaded.model, target, extra=extra)
    return target


def test_json_says_which_window_was_searched(tmp_path: Path, checkpoints: dict[str, Path]) -> None:
    image = _write_rgb(tmp_path / "wide.png", _image(600, 900))
    assert _detect(image, "--checkpoint", checkpoints["rgb224"], "--out-dir", tmp_path) == 0
    result = json.loads((tmp_path / "wide_grasps.json").read_text())
    assert result["window"] == {"left": 270, "top": 120, "size": 360, "resized_to": 224, "note": SEARCH_NOTE}
    assert "centred 360x360 window" in SEARCH_NOTE and "not found" in SEARCH_NOTE
    for grasp in result["grasps"]:  # every grasp lies in the searched window, none in the rest of the image
        corners = np.array(grasp["corners"])
        assert 270 - 1 <= corners[:, 0].mean() <= 270 + 361 and 120 - 1 <= corners[:, 1].mean() <= 120 + 361


def test_weights_without_or_with_a_stale_key_load_with_a_warning(tmp_path: Path, checkpoints: dict[str, Path],
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    fresh = make_key("detector", entries=["graspsr_lib.grasp.training"], config={"test": 1}).as_record()
    stale = json.loads(json.dumps(fresh))
    stale["inputs"]["code"]["graspsr_lib.grasp.loss"] = "0" * 64  # trained by another loss
    image = _write_rgb(tmp_path / "scene.png", _image(480, 640))
    cases = {"none": None, "fresh": fresh, "stale": stale}
    expected = {
        "none": r"none\.pt: records no cache key, so whether the current code would produce these weights is unknown",
        "stale": r"stale\.pt: stale weights, the current code would not produce them \(code of "
                 r"graspsr_lib\.grasp\.loss changed\)",
    }
    for name, record in cases.items():
        path = _with_key(checkpoints["rgb224"], tmp_path / f"{name}.pt", record)
        if name == "fresh":
            committed = load_committed_detector(path)
            assert committed.warnings == []
        else:
            with pytest.warns(UserWarning, match=expected[name]):
                committed = load_committed_detector(path)
            assert len(committed.warnings) == 1 and REGENERATE_COMMAND in committed.warnings[0]
            assert REGENERATE_COMMAND == "graspsr run 03_cornell_grasp_detection --profile default"
        out = tmp_path / f"out_{name}"
        assert _detect(image, "--checkpoint", path, "--out-dir", out) == 0
        err = capsys.readouterr().err
        result = json.loads((out / "scene_grasps.json").read_text())
        assert result["warnings"] == committed.warnings
        assert (f"graspsr detect: warning: {committed.warnings[0]}" in err) if committed.warnings else err == ""
        assert len(result["grasps"]) == 5  # loaded and used despite the warning


def test_the_committed_ours360_loads_safely() -> None:
    path = default_checkpoint()
    if not path.is_file():
        pytest.skip(f"{path} is not in this checkout")
    assert torch.load(path, map_location="cpu", weights_only=True)  # readable by the safe loader as stored
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        committed = load_committed_detector(path)
    assert committed.model.config.backbone == "darknet19" and committed.model.config.input_size == (360, 360)
    if CACHE_KEY_ENTRY not in committed.extra:  # written before weights carried their key: a warning, not a refusal
        assert [str(w.message) for w in caught] == committed.warnings
        assert "records no cache key" in committed.warnings[0] and REGENERATE_COMMAND in committed.warnings[0]


def test_grasp_centres_are_clipped_to_the_image() -> None:
    from graspsr_lib.grasp.detect import clip_to_image
    from graspsr_lib.grasp.inference import Detections
    from graspsr_lib.grasp.rectangles import grasp_to_corners

    grasps = np.array([[50.0, 40.0, 0.3, 30.0, 10.0],     # inside: unchanged
                       [-12.0, 40.0, 0.5, 30.0, 10.0],    # left of the image
                       [700.0, 500.0, 1.0, 20.0, 8.0],    # beyond the bottom-right corner
                       [320.0, -0.5, -0.2, 25.0, 12.0]])  # just above the top
    found = Detections(grasp_to_corners(grasps), grasps, np.array([0.9, 0.8, 0.7, 0.6]))
    clipped, which = clip_to_image(found, (480, 640))
    assert which.tolist() == [False, True, True, True]
    np.testing.assert_allclose(clipped.grasps[:, :2], [[50.0, 40.0], [0.0, 40.0], [640.0, 480.0], [320.0, 0.0]])
    np.testing.assert_array_equal(clipped.grasps[:, 2:], grasps[:, 2:])  # angle and size kept
    np.testing.assert_allclose(clipped.corners, grasp_to_corners(clipped.grasps))
    np.testing.assert_array_equal(clipped.probability, found.probability)
    np.testing.assert_array_equal(grasps[1], [-12.0, 40.0, 0.5, 30.0, 10.0])  # the input is not modified


def test_detect_never_reports_a_centre_outside_the_image(tmp_path: Path, checkpoints: dict[str, Path]) -> None:
    # a small image (used whole): border cells of a detector with random biases predict centres beyond it
    rgb = _image(64, 96, seed=3)
    path = _write_rgb(tmp_path / "small.png", rgb)
    assert _detect(path, "--checkpoint", checkpoints["rgb224"], "--out-dir", tmp_path / "out", "--top-k", "20") == 0
    grasps = json.loads((tmp_path / "out" / "small_grasps.json").read_text())["grasps"]
    assert grasps
    for g in grasps:
        assert 0.0 <= g["x"] <= 96.0 and 0.0 <= g["y"] <= 64.0
