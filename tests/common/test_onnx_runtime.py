"""Runtimes as a choice: availability, the fallback to torch with its reason, the recorded auto choice,
and an ONNX session's outputs against torch's."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn as nn

from graspsr_lib.common import onnx_runtime as rt


def _block(monkeypatch: pytest.MonkeyPatch, module: str) -> None:
    """Make ``import module`` fail as if the package were not installed."""
    monkeypatch.setitem(sys.modules, module, None)


def test_backend_names_are_checked() -> None:
    assert rt.check_backend("auto") == "auto"
    with pytest.raises(ValueError, match="expected one of torch, onnxruntime, openvino, auto"):
        rt.check_backend("tensorrt")
    with pytest.raises(ValueError, match="expected one of torch, onnxruntime, openvino$"):
        rt.check_backend("auto", allow_auto=False)


def test_a_missing_runtime_is_unavailable_with_its_reason(monkeypatch: pytest.MonkeyPatch) -> None:
    assert rt.available_backends() == ["torch", "onnxruntime", "openvino"]  # pinned in environment.txt
    _block(monkeypatch, "onnxruntime")
    reason = rt.unavailable_reason("onnxruntime")
    assert reason is not None and "'onnxruntime' package cannot be imported" in reason
    assert rt.available_backends() == ["torch", "openvino"]
    with pytest.raises(ValueError, match="--backend onnxruntime: onnxruntime: the 'onnxruntime' package"):
        rt.choose_backend("onnxruntime", model_key="m", timers={})


def _sleeper(seconds: float):
    def make():
        return lambda: time.sleep(seconds)
    return make


def test_auto_falls_back_to_torch_when_no_runtime_imports(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    _block(monkeypatch, "onnxruntime")
    _block(monkeypatch, "openvino")
    choice = rt.choose_backend("auto", model_key="m", root=tmp_path, repeats=1,
                               timers={"torch": _sleeper(0.0), "onnxruntime": _sleeper(0.0)})
    assert choice.backend == "torch"
    assert set(choice.unavailable) == {"onnxruntime", "openvino"}
    assert "only runtime available" in choice.reason and "'onnxruntime' package cannot be imported" in choice.reason
    recorded = json.loads(next((tmp_path / rt.CHOICE_FOLDER).glob("*.json")).read_text())
    assert recorded["choice"]["backend"] == "torch" and "onnxruntime" in recorded["choice"]["unavailable"]
    assert recorded["key"]["model_key"] == "m" and "onnxruntime" in recorded["key"]["packages"]


def test_auto_takes_the_fastest_and_reuses_the_record(tmp_path: Path) -> None:
    timers = {"torch": _sleeper(0.03), "onnxruntime": _sleeper(0.001), "openvino": _sleeper(0.01)}
    choice = rt.choose_backend("auto", model_key="fast", timers=timers, root=tmp_path, repeats=3)
    assert choice.backend == "onnxruntime"
    assert choice.timings_ms["torch"] > choice.timings_ms["openvino"] > choice.timings_ms["onnxruntime"]

    def never():
        raise AssertionError("a recorded choice must not be measured again")

    again = rt.choose_backend("auto", model_key="fast", root=tmp_path, timers={"torch": never})
    assert again.backend == "onnxruntime" and "recorded in" in again.reason
    other = rt.choose_backend("auto", model_key="another model", root=tmp_path, repeats=1,
                              timers={"torch": _sleeper(0.0)})
    assert other.backend == "torch"  # a different key is measured, not read from the first record


def test_a_runtime_failing_on_the_model_is_counted_out_with_the_reason(tmp_path: Path) -> None:
    def broken():
        raise RuntimeError("unsupported operator")

    choice = rt.choose_backend("auto", model_key="b", root=tmp_path, repeats=1,
                               timers={"torch": _sleeper(0.01), "onnxruntime": broken, "openvino": _sleeper(0.0)})
    assert choice.backend == "openvino"
    assert "unsupported operator" in choice.unavailable["onnxruntime"]


@pytest.mark.parametrize("backend", ["onnxruntime", "openvino"])
def test_an_onnx_session_matches_torch(tmp_path: Path, backend: str) -> None:
    torch.manual_seed(0)
    net = nn.Sequential(nn.Conv2d(3, 8, 3, padding=1), nn.ReLU(), nn.Conv2d(8, 2, 1)).eval()
    x = torch.rand(2, 3, 20, 28)
    path = tmp_path / "net.onnx"
    torch.onnx.export(net, (x,), str(path), dynamo=False, input_names=["x"], output_names=["y"], opset_version=17)
    session = rt.OnnxSession(path, backend, threads=1)
    with torch.no_grad():
        expected = net(x).numpy()
    got = session.run(x.numpy())
    assert got.dtype == np.float32 and got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-5)
    # fp32 by default on any CPU: on one with native bf16 OpenVINO would otherwise compute in bf16
    assert session.describe()["backend"] == backend and session.describe()["precision"] == "fp32"
    with pytest.raises(FileNotFoundError, match="no ONNX file"):
        rt.OnnxSession(tmp_path / "absent.onnx", backend)
    with pytest.raises(ValueError, match="precision='fp16'; expected one of fp32, bf16, auto"):
        rt.OnnxSession(path, backend, precision="fp16")


def test_session_precision_auto_follows_the_cpu_and_bf16_is_openvino_only(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    net = nn.Sequential(nn.Conv2d(3, 4, 3, padding=1)).eval()
    x = torch.rand(1, 3, 16, 16)
    path = tmp_path / "net.onnx"
    torch.onnx.export(net, (x,), str(path), dynamo=False, input_names=["x"], output_names=["y"], opset_version=17)
    with pytest.raises(ValueError, match="ONNX Runtime's CPU provider computes in fp32"):
        rt.OnnxSession(path, "onnxruntime", precision="bf16")
    assert rt.OnnxSession(path, "onnxruntime", precision="auto").precision == "fp32"
    if rt.unavailable_reason("openvino") is not None:
        pytest.skip(rt.unavailable_reason("openvino"))
    native = rt.default_precision() == "bf16"
    monkeypatch.setattr(rt, "default_precision", lambda: "fp32")
    assert rt.OnnxSession(path, "openvino", precision="auto").precision == "fp32"
    if not native:  # OpenVINO's bf16 hint needs a CPU with native bf16
        return
    monkeypatch.setattr(rt, "default_precision", lambda: "bf16")
    assert rt.OnnxSession(path, "openvino", precision="auto").precision == "bf16"
    assert rt.OnnxSession(path, "openvino").precision == "fp32"
    session = rt.OnnxSession(path, "openvino", precision="bf16")
    with torch.no_grad():
        expected = net(x).numpy()
    got = session.run(x.numpy())
    assert session.precision == "bf16" and np.abs(got - expected).max() < 0.05
