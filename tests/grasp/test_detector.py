"""The detector: output layout, bad input, weight size, checkpoints that refuse other configurations."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from graspsr_lib.common.checkpoints import save_checkpoint as save_plain_checkpoint
from graspsr_lib.grasp.detector import (
    CHECKPOINT_KIND,
    DetectorConfig,
    build_detector,
    load_checkpoint,
    load_weights,
    save_checkpoint,
    weight_size_mb,
)
from graspsr_lib.grasp.encoding import THESIS_ANCHORS

TINY = 1 / 16


@pytest.fixture(scope="module")
def tiny() -> torch.nn.Module:
    return build_detector("darknet19", input_size=360, width_mult=TINY).eval()


@pytest.mark.parametrize("backbone", ["alexnet", "darknet19", "resnet50"])
def test_raw_layout(backbone: str) -> None:
    model = build_detector(backbone, input_size=224, width_mult=TINY).eval()
    with torch.no_grad():
        raw = model(torch.rand(2, 3, 224, 224))
    assert raw.shape == (2, 7, 5 + 18, 7, 7)
    assert model.grid_shape(360, 360) == (12, 12)
    direct = build_detector(backbone, input_size=360, width_mult=TINY, offset=False).eval()
    with torch.no_grad():
        assert direct(torch.rand(1, 3, 360, 360)).shape == (1, 1, 23, 12, 12)


def test_defaults_record_the_thesis_setting(tiny: torch.nn.Module) -> None:
    np.testing.assert_array_equal(tiny.anchors, THESIS_ANCHORS)
    assert tiny.stride == 32 and tiny.n_angle_classes == 18 and tiny.pretrained is None
    description = tiny.describe()
    assert description["backbone"] == "darknet19" and description["input_size"] == [360, 360]
    assert description["pretrained"] is None and description["weight_size_mb"] == pytest.approx(weight_size_mb(tiny))
    assert build_detector("alexnet", input_size=224, width_mult=TINY, offset=False).anchors is None
    with pytest.raises(ValueError, match="offset=False regresses x, y, w, h directly"):
        build_detector("alexnet", input_size=224, width_mult=TINY, offset=False, anchors=THESIS_ANCHORS)


def test_weight_size_counts_parameters_and_buffers_at_fp32() -> None:
    model = build_detector("resnet50", input_size=224, width_mult=TINY)
    floats = sum(p.numel() for p in model.parameters())
    floats += sum(b.numel() for b in model.buffers() if b.is_floating_point())
    counters = sum(b.numel() for b in model.buffers() if not b.is_floating_point())
    assert weight_size_mb(model) == pytest.approx((4 * floats + 8 * counters) / 2**20)
    assert weight_size_mb(model.to(torch.bfloat16)) == pytest.approx((4 * floats + 8 * counters) / 2**20)


def test_bad_input_names_what_was_expected(tiny: torch.nn.Module) -> None:
    with pytest.raises(ValueError, match="smaller than the network stride: expected at least 32x32"):
        tiny(torch.rand(1, 3, 16, 360))
    with pytest.raises(ValueError, match=r"expected 3 channels \(RGB\)"):
        tiny(torch.rand(1, 4, 64, 64))
    image = torch.rand(1, 3, 64, 64)
    image[0, 2, 5, 5] = float("nan")
    with pytest.raises(ValueError, match="NaN or infinite values; expected finite RGB values"):
        tiny(image)
    with pytest.raises(ValueError, match="expected a float tensor"):
        tiny(torch.zeros(1, 3, 64, 64, dtype=torch.uint8))
    rgd = build_detector("darknet19", input_size=360, width_mult=TINY, channels="rgd")
    with pytest.raises(ValueError, match=r"RG-D \(R, G, depth\)"):
        rgd(image)


def test_checkpoint_round_trip(tmp_path: Path, tiny: torch.nn.Module) -> None:
    path = tmp_path / "detector.pt"
    tiny.pretrained = {"backbone": "darknet19", "sha256": "ab" * 32}
    save_checkpoint(tiny, path, extra={"epoch": 3, "history": [1.0, 0.5]})
    tiny.pretrained = None
    loaded, extra = load_checkpoint(path, expected=tiny.config)
    assert extra == {"epoch": 3, "history": [1.0, 0.5]}
    assert loaded.pretrained == {"backbone": "darknet19", "sha256": "ab" * 32}
    x = torch.rand(1, 3, 96, 128)
    with torch.no_grad():
        torch.testing.assert_close(loaded.eval()(x), tiny(x))
    fresh = build_detector("darknet19", input_size=360, width_mult=TINY)
    assert load_weights(fresh, path)["epoch"] == 3
    with torch.no_grad():
        torch.testing.assert_close(fresh.eval()(x), tiny(x))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"backbone": "resnet50"}, "backbone 'darknet19' \\(expected 'resnet50'\\)"),
        ({"input_size": 224}, "input_size \\(360, 360\\) \\(expected \\(224, 224\\)\\)"),
        ({"channels": "rgd"}, "channels 'rgb' \\(expected 'rgd'\\)"),
        ({"offset": False}, "offset True \\(expected False\\)"),
    ],
)
def test_checkpoint_of_another_configuration_is_refused(
    tmp_path: Path, tiny: torch.nn.Module, kwargs: dict, message: str
) -> None:
    path = tmp_path / "detector.pt"
    save_checkpoint(tiny, path)
    settings = {"backbone": "darknet19", "input_size": 360, "width_mult": TINY, **kwargs}
    other = build_detector(settings.pop("backbone"), **settings)
    with pytest.raises(ValueError, match="checkpoint holds a darknet19 at 360x360 RGB.*" + message):
        load_weights(other, path)
    with pytest.raises(ValueError, match=message):
        load_checkpoint(path, expected=other.config)


def test_not_a_checkpoint_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, path)
    with pytest.raises(ValueError, match=r"other\.pt: not a grasp-detector checkpoint"):
        load_checkpoint(path)
    with pytest.raises(ValueError, match=r"absent\.pt: no such file; expected a graspsr 'grasp_detector' checkpoint"):
        load_checkpoint(tmp_path / "absent.pt")
    with pytest.raises(ValueError, match=r"folder: a folder; expected a graspsr 'grasp_detector' checkpoint"):
        load_checkpoint((tmp_path / "folder").mkdir() or tmp_path / "folder")
    save_plain_checkpoint(tmp_path / "resume.pt", "grasp_detector_resume", {"epoch": 1})
    with pytest.raises(ValueError, match=r"resume\.pt: a 'grasp_detector_resume' checkpoint, not grasp-detector"):
        load_checkpoint(tmp_path / "resume.pt")
    (tmp_path / "cut.pt").write_bytes(b"")
    with pytest.raises(ValueError, match=r"cut\.pt: not a readable checkpoint"):
        load_checkpoint(tmp_path / "cut.pt")


def test_checkpoints_record_their_kind_and_files_without_one_still_load(tmp_path: Path, tiny: torch.nn.Module) -> None:
    path = tmp_path / "new.pt"
    save_checkpoint(tiny, path, extra={"epoch": 2})
    stored = torch.load(path, weights_only=True)
    assert stored["kind"] == CHECKPOINT_KIND and stored["format"] == 1
    # the layout before kinds were recorded (the committed ours360.pt): read, with the same weights
    legacy = tmp_path / "legacy.pt"
    torch.save({"format": "graspsr-grasp-detector", "version": 1, "config": tiny.config.as_dict(),
                "pretrained": None, "state_dict": tiny.state_dict(), "extra": {"epoch": 2}}, legacy)
    loaded = load_checkpoint(legacy, expected=tiny.config)
    assert loaded.extra == {"epoch": 2}
    for name, value in tiny.state_dict().items():
        assert torch.equal(loaded.model.state_dict()[name], value), name
    torch.save({"format": "graspsr-grasp-detector", "version": 2, "config": {}}, legacy)
    with pytest.raises(ValueError, match=r"legacy\.pt: not a grasp-detector checkpoint"):
        load_checkpoint(legacy)
    with pytest.raises(TypeError, match=r"bad\.pt .*payload holds objects a safe load refuses"):
        save_checkpoint(tiny, tmp_path / "bad.pt", extra={"rng": np.random.default_rng(0)})
    assert not (tmp_path / "bad.pt").exists()


def test_config_dict_round_trip(tiny: torch.nn.Module) -> None:
    assert DetectorConfig.from_dict(tiny.config.as_dict()) == tiny.config
    assert tiny.config.describe() == "darknet19 at 360x360 RGB, width 0.0625, offset with 7 anchors, 18 angle classes"
