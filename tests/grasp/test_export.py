"""ONNX export of the detector: round trip, parity with torch (random inputs and the reference Cornell
images), ``graspsr detect --backend``, int8 refused without VNNI, the robot-trial top-k check."""
from __future__ import annotations

import json
import warnings
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
import torch

from graspsr_lib import paths
from graspsr_lib.common.cache import make_key
from graspsr_lib.common.cpu import cpu_capabilities
from graspsr_lib.grasp import export as ex
from graspsr_lib.grasp.detect import CACHE_KEY_ENTRY, default_checkpoint, detection_window, load_committed_detector
from graspsr_lib.grasp.detector import build_detector, save_checkpoint
from graspsr_lib.grasp.inference import CropDetector, detect_in_window
from graspsr_lib.runner.cli import main

RUNTIMES = ("onnxruntime", "openvino")
#: Tolerance of the raw outputs (logits and offsets, order 1-10): float32 reassociation in folded convolutions.
RAW_ATOL = 2e-3


def _tiny(size: int = 224, seed: int = 0):
    """An untrained narrow Darknet-19 with non-trivial batch-norm statistics (so that folding matters)."""
    torch.manual_seed(seed)
    model = build_detector("darknet19", input_size=size, width_mult=0.125)
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.normal_(0, 0.2)
                module.running_var.uniform_(0.5, 2.0)
                module.weight.normal_(1, 0.2)
        model.detection.bias.normal_(0, 1)
    return model.eval()


@pytest.fixture(scope="module")
def tiny_export(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("export")
    model = _tiny()
    key = make_key("detector", entries=["graspsr_lib.grasp.training"], config={"test": "export"})
    checkpoint = folder / "tiny.pt"
    save_checkpoint(model, checkpoint, extra={CACHE_KEY_ENTRY: key.as_record()})
    exported = ex.export_detector(model, folder / "tiny.onnx", checkpoint=checkpoint,
                                  extra={CACHE_KEY_ENTRY: key.as_record()})
    return model, exported, checkpoint, key


def test_export_writes_a_valid_graph_and_a_complete_sidecar(tiny_export) -> None:
    model, exported, checkpoint, key = tiny_export
    onnx.checker.check_model(str(exported.onnx))
    graph = onnx.load(str(exported.onnx)).graph
    assert not any(node.op_type == "BatchNormalization" for node in graph.node)  # folded
    sidecar = json.loads(exported.sidecar.read_text())
    assert sidecar["config"] == model.config.as_dict()
    assert sidecar["input"]["shape"] == ["N", 3, 224, 224] and sidecar["input"]["channels"] == "rgb"
    assert sidecar["output"]["anchors"] == [list(a) for a in model.config.anchors]
    assert sidecar["output"]["n_angle_classes"] == 18 and sidecar["output"]["stride_px"] == 32
    assert sidecar["input"]["normalisation_in_graph"] == {"mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]}
    assert sidecar["provenance"]["cache_key"]["digest"] == key.digest
    assert len(sidecar["provenance"]["sha256"]) == 64
    assert sidecar["packages"]["onnx"] is not None
    with pytest.raises(ValueError, match="ending in .onnx"):
        ex.export_detector(model, exported.onnx.with_suffix(".bin"))


@pytest.mark.parametrize("backend", RUNTIMES)
def test_runtimes_match_torch_on_random_inputs(tiny_export, backend: str) -> None:
    model, exported, _, _ = tiny_export
    runner = ex.OnnxDetector(exported.onnx, backend, threads=2)
    x = torch.rand(3, 3, 224, 224, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        expected = model(x)
    got = runner(x)
    assert got.shape == expected.shape == (3, 7, 23, 7, 7)
    np.testing.assert_allclose(got.numpy(), expected.numpy(), rtol=1e-3, atol=RAW_ATOL)
    decoded, reference = runner.decode(got), model.decode(expected)
    assert torch.equal(decoded.probability.argmax(1), reference.probability.argmax(1))
    with pytest.raises(ValueError, match=r"expects \(N, 3, 224, 224\)"):
        runner(torch.rand(1, 3, 256, 256))


def _reference_images(cornell: Path) -> list[Path]:
    images = sorted(cornell.rglob("pcd*r.png"))
    if not images:
        pytest.skip(f"no Cornell reference images (pcd*r.png) under {cornell}")
    return images


@pytest.fixture(scope="module")
def committed(tmp_path_factory: pytest.TempPathFactory):
    checkpoint = default_checkpoint()
    if not checkpoint.is_file():
        pytest.skip(f"committed detector {checkpoint} absent (run `graspsr run 03_cornell_grasp_detection`)")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loaded = load_committed_detector(checkpoint)
    exported = ex.export_detector(loaded.model, tmp_path_factory.mktemp("ours") / "ours360.onnx",
                                  checkpoint=checkpoint, extra=loaded.extra)
    return loaded.model.eval(), exported, checkpoint


def _read_rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


@pytest.mark.parametrize("backend", RUNTIMES)
def test_top1_identical_on_the_reference_cornell_images(cornell_reference: Path, committed, backend: str) -> None:
    model, exported, _ = committed
    runner = ex.OnnxDetector(exported.onnx, backend, threads=2)
    images = _reference_images(cornell_reference)
    for path in images:
        rgb = _read_rgb(path)
        depth = np.zeros(rgb.shape[:2], np.float32)
        window = detection_window(rgb.shape[:2], model.config.input_size[0])
        a = detect_in_window(model, rgb, depth, window, k=1)
        b = detect_in_window(runner, rgb, depth, window, k=1)
        assert ex.same_topk(a, b) is None, f"{path.name}: {ex.same_topk(a, b)}"
        np.testing.assert_allclose(b.probability, a.probability, atol=1e-4)


def test_detect_cli_onnxruntime_gives_the_torch_top_grasp(cornell_reference: Path, committed, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """Acceptance: ``graspsr detect --backend onnxruntime`` on a reference image = the torch backend's top grasp."""
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "cache"))
    _, _, checkpoint = committed
    image = _reference_images(cornell_reference)[0]
    results = {}
    for backend in ("torch", "onnxruntime", "auto"):
        out = tmp_path / backend
        assert main(["detect", str(image), "--checkpoint", str(checkpoint), "--out-dir", str(out),
                     "--backend", backend]) == 0
        results[backend] = json.loads((out / f"{image.stem}_grasps.json").read_text())
    top = {b: np.array(r["grasps"][0]["corners"]) for b, r in results.items()}
    np.testing.assert_allclose(top["onnxruntime"], top["torch"], atol=0.01)
    np.testing.assert_allclose(top["auto"], top["torch"], atol=0.01)
    assert results["onnxruntime"]["backend"]["backend"] == "onnxruntime"
    assert results["torch"]["backend"]["backend"] == "torch"
    auto = results["auto"]["backend"]
    assert auto["requested"] == "auto" and set(auto["timings_ms"]) == {"torch", "onnxruntime", "openvino"}
    assert list((tmp_path / "cache" / "backend_choice").glob("*.json"))
    assert list((tmp_path / "cache" / "onnx_exports").glob("*/detector.onnx"))


def test_detect_cli_refuses_a_runtime_for_a_small_image(tmp_path: Path, tiny_export, capsys,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "cache"))
    _, _, checkpoint, _ = tiny_export
    image = tmp_path / "small.png"
    cv2.imwrite(str(image), np.full((200, 240, 3), 90, np.uint8))
    assert main(["detect", str(image), "--checkpoint", str(checkpoint), "--backend", "openvino",
                 "--out-dir", str(tmp_path / "o")]) == 2
    assert "exported graph takes 224x224" in capsys.readouterr().err
    assert main(["detect", str(image), "--checkpoint", str(checkpoint), "--backend", "auto",
                 "--out-dir", str(tmp_path / "o")]) == 0
    recorded = json.loads((tmp_path / "o" / "small_grasps.json").read_text())["backend"]
    assert recorded["backend"] == "torch" and "resized to" in recorded["reason"]


def test_export_cli_writes_the_detector_files(tmp_path: Path, tiny_export, capsys) -> None:
    _, _, checkpoint, _ = tiny_export
    assert main(["export", "detector", "--checkpoint", str(checkpoint), "--out-dir", str(tmp_path / "x")]) == 0
    assert capsys.readouterr().out.split() == [str(tmp_path / "x" / "tiny.onnx"), str(tmp_path / "x" / "tiny.json")]


# ------------------------------------------------------------------------------------------- int8

NO_VNNI = replace(cpu_capabilities(ask_torch=False), avx512_vnni=False, avx_vnni=False, amx_int8=False)


def test_int8_is_refused_without_vnni_unless_forced(tiny_export, tmp_path: Path, capsys,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    _, exported, checkpoint, _ = tiny_export
    assert "has none" in ex.int8_refusal(allow_slow=False, caps=NO_VNNI)
    assert ex.int8_refusal(allow_slow=True, caps=NO_VNNI) is None
    assert ex.int8_refusal(allow_slow=False, caps=replace(NO_VNNI, avx512_vnni=True)) is None
    with pytest.raises(ex.Int8Unsupported, match="--allow-slow-int8"):
        ex.quantize_detector_int8(exported.onnx, [np.zeros((3, 224, 224), np.float32)], tmp_path / "q.onnx",
                                  caps=NO_VNNI)
    monkeypatch.setattr(ex, "cpu_capabilities", lambda **_: NO_VNNI)
    assert main(["export", "detector", "--checkpoint", str(checkpoint), "--out-dir", str(tmp_path / "q"),
                 "--int8", "--calibration-dir", str(tmp_path)]) == 2
    assert "VNNI" in capsys.readouterr().err
    assert not (tmp_path / "q").exists()


def test_forced_int8_writes_a_quantised_graph_close_to_fp32(tiny_export, tmp_path: Path) -> None:
    model, exported, _, _ = tiny_export
    rng = np.random.default_rng(0)
    calibration = [rng.random((3, 224, 224), dtype=np.float32) for _ in range(4)]
    int8 = ex.quantize_detector_int8(exported.onnx, calibration, tmp_path / "tiny_int8.onnx", allow_slow=True,
                                     caps=NO_VNNI)
    ops = {node.op_type for node in onnx.load(str(int8)).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    assert json.loads(int8.with_suffix(".json").read_text())["precision"]["calibration_images"] == 4
    x = calibration[0][None]
    got = ex.OnnxDetector(int8, "onnxruntime").raw(x)
    with torch.no_grad():
        expected = model(torch.from_numpy(x)).numpy()
    assert np.abs(got - expected).mean() < 0.1 * np.abs(expected).mean()  # quantised, not garbage


def test_int8_falls_back_to_onnx_shape_inference(tiny_export, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """ONNX Runtime's symbolic shape inference fails on the real Darknet-19 detector graphs ("Incomplete symbolic
    shape inference"): the pre-processing is retried with ONNX's own shape inference and the sidecar says so."""
    from onnxruntime.quantization import shape_inference

    _, exported, _, _ = tiny_export
    real = shape_inference.quant_pre_process
    calls = []

    def failing_symbolic(*args, **kwargs):
        calls.append(kwargs.get("skip_symbolic_shape", False))
        if not kwargs.get("skip_symbolic_shape", False):
            raise Exception("Incomplete symbolic shape inference")
        return real(*args, **kwargs)

    monkeypatch.setattr(shape_inference, "quant_pre_process", failing_symbolic)
    calibration = [np.random.default_rng(1).random((3, 224, 224), dtype=np.float32)]
    int8 = ex.quantize_detector_int8(exported.onnx, calibration, tmp_path / "q.onnx", allow_slow=True, caps=NO_VNNI)
    assert calls == [False, True]
    assert json.loads(int8.with_suffix(".json").read_text())["precision"]["symbolic_shape_inference"] is False
    assert {"QuantizeLinear", "DequantizeLinear"} <= {node.op_type for node in onnx.load(str(int8)).graph.node}


# -------------------------------------------------------------------------------- robot-trial check


def _crops(n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(3)
    out = []
    for _ in range(n):
        rgb = (rng.random((360, 360, 3)) * 60).astype(np.uint8)
        x0, y0 = rng.integers(60, 240, size=2)
        cv2.rectangle(rgb, (int(x0), int(y0)), (int(x0) + 70, int(y0) + 18), (230, 200, 80), -1)
        out.append((rgb, np.full((360, 360), 0.6, np.float32)))
    return out


def test_crop_detector_backend_and_the_trial_check(tiny_export) -> None:
    model, exported, _, _ = tiny_export
    crops = _crops(4)
    adapter = CropDetector(model, "Ours(224)", backend="onnxruntime", onnx_path=exported.onnx)
    torch_adapter = CropDetector(model, "Ours(224)")
    assert adapter.backend == "onnxruntime" and torch_adapter.backend == "torch"
    assert ex.same_topk(torch_adapter.detect(*crops[0]), adapter.detect(*crops[0])) is None
    check = ex.trial_topk_check(model, crops, "openvino", k=5, onnx_path=exported.onnx)
    assert check.identical and check.n_images == 4 and not check.mismatches
    assert ex.trial_backend(model, crops, "onnxruntime") == ("onnxruntime", pytest.approx(
        "onnxruntime: identical top-5 to torch on all 4 trial images"))


def test_the_trial_check_keeps_torch_when_another_runtime_differs(tiny_export, tmp_path: Path) -> None:
    model, _, _, _ = tiny_export
    other = ex.export_detector(_tiny(seed=7), tmp_path / "other.onnx")  # another network's graph
    check = ex.trial_topk_check(model, _crops(3), "onnxruntime", onnx_path=other.onnx)
    assert not check.identical and len(check.mismatches) >= 1
    assert check.mismatches[0][0] == 0
