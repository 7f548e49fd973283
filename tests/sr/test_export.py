"""ONNX export of SR modules and EMBSR chains: round trips (both exporters), chains run by ONNX Runtime /
OpenVINO equal to torch's, Set5 PSNR within 0.01 dB of torch, ``graspsr upscale --backend``."""
from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from PIL import Image

from graspsr_lib.runner.commands import add_upscale_command
from graspsr_lib.sr import export as sx
from graspsr_lib.sr import upscale
from graspsr_lib.sr.embsr import Chain, run_chain
from graspsr_lib.sr.metrics import psnr
from graspsr_lib.sr.networks import build_network
from graspsr_lib.sr.training import TrainConfig, TrainedModule

RUNTIMES = ("onnxruntime", "openvino")


def _module(network: str, seed: int, **kwargs) -> TrainedModule:
    torch.manual_seed(seed)
    net = build_network(network, scale=2, **kwargs).eval()
    with torch.no_grad():
        for p in net.parameters():
            p.add_(0.01 * torch.randn_like(p))  # not the zero-initialised tail of a fresh network
    return TrainedModule(model=net, config=TrainConfig(network=network, network_kwargs=kwargs, scale=2),
                         fingerprint=f"fp{seed}", data_fingerprint="data", history=[], wall_time_s=0.0,
                         iterations_done=0)


@pytest.fixture(scope="module")
def tiny_chain() -> Chain:
    """A x4 chain of two tiny EDSR x2 modules (TorchScript exporter, dynamic sizes)."""
    a = _module("edsr", 0, n_resblocks=1, n_feats=8)
    b = _module("edsr", 1, n_resblocks=1, n_feats=8)
    return Chain("tiny x4", (("a", a), ("b", b)), self_ensemble=True)


@pytest.mark.parametrize("backend", RUNTIMES)
def test_a_module_round_trips_at_any_size(tmp_path: Path, tiny_chain: Chain, backend: str) -> None:
    name, module = tiny_chain.modules[0]
    path = sx.export_sr_module(name, module, tmp_path)
    onnx.checker.check_model(str(path))
    sidecar = json.loads(path.with_suffix(".json").read_text())
    assert sidecar["scale"] == 2 and sidecar["network"] == "edsr" and sidecar["dynamic_size"] is True
    assert sidecar["provenance"]["fingerprint"] == "fp0" and sidecar["input"]["shape"] == ["N", 3, "h", "w"]
    network = sx.OnnxSRNetwork(name, module, tmp_path, backend)
    assert list(network.parameters()) == []
    for shape in ((1, 3, 17, 23), (2, 3, 32, 32)):
        x = torch.rand(*shape)
        with torch.no_grad():
            expected = module.model(x)
        np.testing.assert_allclose(network(x).numpy(), expected.numpy(), atol=1e-5)


@pytest.mark.parametrize("backend", RUNTIMES)
def test_a_chain_run_by_a_runtime_equals_torch(tmp_path: Path, tiny_chain: Chain, backend: str) -> None:
    image = (np.random.default_rng(0).random((21, 30, 3)) * 255).astype(np.uint8)
    onnx_version = sx.onnx_chain(tiny_chain, backend, tmp_path)
    assert onnx_version.module_names == tiny_chain.module_names and onnx_version.scale == 4
    record = json.loads((tmp_path / sx.CHAIN_FILE).read_text())
    assert [m["name"] for m in record["modules"]] == ["a", "b"] and record["self_ensemble"] is True
    expected = run_chain(tiny_chain, image, tile=16, overlap=2)
    got = run_chain(onnx_version, image, tile=16, overlap=2)
    assert got.shape == expected.shape == (84, 120, 3)
    differ = np.abs(got.astype(int) - expected.astype(int))
    assert differ.max() <= 1 and (differ > 0).mean() < 0.01  # rounding to 8 bit of float32 noise only


def test_sliced_adaptive_pooling_equals_torch() -> None:
    x = torch.rand(2, 5, 37, 29)
    for bins in (1, 2, 3, 6, (4, 5)):
        torch.testing.assert_close(sx.sliced_adaptive_avg_pool2d(x, bins), torch.nn.functional.adaptive_avg_pool2d(x, bins))


def test_edsr_pp_gets_one_graph_per_input_size(tmp_path: Path) -> None:
    module = _module("edsr_pp", 2, n_resblocks=1, n_feats=8)
    network = sx.OnnxSRNetwork("pp", module, tmp_path, "onnxruntime")
    first = json.loads((tmp_path / "pp_24x24.json").read_text())
    assert first["dynamic_size"] is False and first["input"]["shape"] == ["N", 3, 24, 24]
    for shape in ((1, 3, 24, 28), (1, 3, 37, 29)):  # bins that do not divide the input
        x = torch.rand(*shape)
        with torch.no_grad():
            expected = module.model(x)
        np.testing.assert_allclose(network(x).numpy(), expected.numpy(), atol=1e-5)
    assert {p.name for p in tmp_path.glob("pp_*.onnx")} == {"pp_24x24.onnx", "pp_24x28.onnx", "pp_37x29.onnx"}


def _set5(sr_reference: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    hr_dir, lr_dir = sr_reference / "Set5" / "HR", sr_reference / "Set5" / "LR_bicubic" / "X2"
    pairs = []
    for hr_path in sorted(hr_dir.glob("*.png")):
        lr_files = sorted(lr_dir.glob(f"{hr_path.stem}*.png"))
        if lr_files:
            pairs.append((np.array(Image.open(lr_files[0]).convert("RGB")), np.array(Image.open(hr_path).convert("RGB"))))
    if not pairs:
        pytest.skip(f"no Set5 x2 pairs under {sr_reference / 'Set5'}")
    return pairs


def test_set5_psnr_of_the_trained_x2_chain_within_0_01_db(sr_reference: Path, tmp_path: Path) -> None:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chain, _ = upscale.load_trained_chain(2, self_ensemble=False)
    except FileNotFoundError as error:
        pytest.skip(f"no trained x2 chain: {error}")
    runtimes = {backend: sx.onnx_chain(chain, backend, tmp_path) for backend in RUNTIMES}
    for lr, hr in _set5(sr_reference):
        h, w = 2 * lr.shape[0], 2 * lr.shape[1]
        reference = psnr(run_chain(chain, lr, tile=256, overlap=16), hr[:h, :w], channel="y", shave=2)
        for backend, version in runtimes.items():
            got = psnr(run_chain(version, lr, tile=256, overlap=16), hr[:h, :w], channel="y", shave=2)
            assert abs(got - reference) < 0.01, f"{backend}: {got:.4f} dB vs torch {reference:.4f} dB"


def test_upscale_backend_is_recorded(tmp_path: Path, tiny_chain: Chain, monkeypatch: pytest.MonkeyPatch) -> None:
    from graspsr_lib import paths

    monkeypatch.setenv(paths.CACHE_DIR_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(upscale, "load_trained_chain", lambda scale, **kw: (
        Chain(tiny_chain.name, tiny_chain.modules, kw.get("self_ensemble", True)), {"source": "test", "warnings": []}))
    image = tmp_path / "in.png"
    Image.fromarray((np.random.default_rng(1).random((12, 14, 3)) * 255).astype(np.uint8)).save(image)
    parser = argparse.ArgumentParser()
    add_upscale_command(parser.add_subparsers(dest="command"))
    outputs = {}
    for backend in ("torch", "openvino", "auto"):
        args = parser.parse_args(["upscale", str(image), "--scale", "4", "--no-self-ensemble", "--backend", backend,
                                  "--out", str(tmp_path / f"{backend}.png")])
        assert upscale.run_upscale(args) == 0
        png = Image.open(tmp_path / f"{backend}.png")
        outputs[backend] = (np.array(png), json.loads(png.text[upscale.PROVENANCE_PNG_KEY])["backend"])
    assert outputs["openvino"][1]["backend"] == "openvino" and outputs["torch"][1]["backend"] == "torch"
    assert outputs["auto"][1]["requested"] == "auto" and outputs["auto"][1]["timings_ms"]
    assert np.abs(outputs["openvino"][0].astype(int) - outputs["torch"][0]).max() <= 1
