"""Configurable int8 quantisation of the exported detector (graspsr_lib.grasp.quantise): nodes kept float,
calibration checks (empty, wrong shape, held-out images refused), int8 outputs close to fp32, the ranges
cache, and the benchmark's recipe selection rule."""
from __future__ import annotations

import importlib.util
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from graspsr_lib import paths
from graspsr_lib.common.cpu import cpu_capabilities
from graspsr_lib.grasp import export as ex
from graspsr_lib.grasp import quantise as q
from graspsr_lib.grasp.detector import build_detector

NO_VNNI = replace(cpu_capabilities(ask_torch=False), avx512_vnni=False, avx_vnni=False, amx_int8=False)
SIZE = 224


def _tiny(seed: int = 0):
    """An untrained narrow Darknet-19 with non-trivial batch-norm statistics."""
    torch.manual_seed(seed)
    model = build_detector("darknet19", input_size=SIZE, width_mult=0.125)
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, torch.nn.BatchNorm2d):
                module.running_mean.normal_(0, 0.2)
                module.running_var.uniform_(0.5, 2.0)
                module.weight.normal_(1, 0.2)
        model.detection.bias.normal_(0, 1)
    return model.eval()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("quantise")
    model = _tiny()
    exported = ex.export_detector(model, folder / "tiny.onnx")
    rng = np.random.default_rng(0)
    calibration = [rng.random((3, SIZE, SIZE), dtype=np.float32) for _ in range(4)]
    return model, exported.onnx, calibration


def _relative_error(model, int8: Path, x: np.ndarray) -> float:
    got = ex.OnnxDetector(int8, "onnxruntime", threads=1).raw(x)
    with torch.no_grad():
        expected = model(torch.from_numpy(x)).numpy()
    return float(np.abs(got - expected).mean() / np.abs(expected).mean())


def test_the_head_is_the_detection_convolution(tiny) -> None:
    _, onnx_path, _ = tiny
    assert q.head_node(onnx_path) == "/detection/Conv"
    assert q.resolve_exclude(onnx_path, (q.HEAD,)) == ["/detection/Conv"]
    with pytest.raises(ValueError, match="not nodes of"):
        q.resolve_exclude(onnx_path, ("/no/such/Conv",))


def test_excluded_nodes_stay_float_and_the_others_are_quantised(tiny, tmp_path: Path) -> None:
    _, onnx_path, calibration = tiny
    convs = [n.name for n in onnx.load(str(onnx_path)).graph.node if n.op_type == "Conv"]
    everything = q.quantise_detector(onnx_path, calibration, tmp_path / "all.onnx", q.QuantConfig("all"),
                                     allow_slow=True, caps=NO_VNNI)
    assert q.float_conv_nodes(everything) == []
    head = q.quantise_detector(onnx_path, calibration, tmp_path / "head.onnx",
                               q.QuantConfig("head", exclude=(q.HEAD,)), allow_slow=True, caps=NO_VNNI)
    assert q.float_conv_nodes(head) == ["/detection/Conv"]
    two = q.quantise_detector(onnx_path, calibration, tmp_path / "two.onnx",
                              q.QuantConfig("two", exclude=(q.HEAD, convs[0])), allow_slow=True, caps=NO_VNNI)
    assert sorted(q.float_conv_nodes(two)) == sorted(["/detection/Conv", convs[0]])
    graph = onnx.load(str(head)).graph
    weight_of_head = [n for n in graph.node if n.name == "/detection/Conv"][0].input[1]
    assert weight_of_head in {t.name for t in graph.initializer}  # the float weight itself
    sidecar = json.loads(head.with_suffix(".json").read_text())["precision"]
    assert sidecar["float_nodes"] == ["/detection/Conv"] and sidecar["calibration_images"] == 4
    assert q.float_conv_nodes(onnx_path) == convs  # the fp32 graph: every convolution float


@pytest.mark.parametrize("config", [q.QuantConfig("minmax_head", exclude=(q.HEAD,)),
                                    q.QuantConfig("pct_rr", calibration="percentile", exclude=(q.HEAD,),
                                                  reduce_range=True),
                                    q.QuantConfig("sym", activation_symmetric=True)],
                         ids=lambda c: c.name)
def test_int8_outputs_close_to_fp32(tiny, tmp_path: Path, config: q.QuantConfig,
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    model, onnx_path, calibration = tiny
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    int8 = q.quantise_detector(onnx_path, calibration, tmp_path / "q.onnx", config, allow_slow=True, caps=NO_VNNI)
    assert list(cwd.iterdir()) == []  # ONNX Runtime's temporary files stay out of the working directory
    assert {"QuantizeLinear", "DequantizeLinear"} <= {n.op_type for n in onnx.load(str(int8)).graph.node}
    assert _relative_error(model, int8, calibration[0][None]) < 0.1  # quantised, not garbage


def test_keeping_the_head_float_is_not_less_accurate(tiny, tmp_path: Path) -> None:
    model, onnx_path, calibration = tiny
    x = np.random.default_rng(5).random((2, 3, SIZE, SIZE), dtype=np.float32)
    errors = {}
    for config in (q.QuantConfig("all"), q.QuantConfig("head", exclude=(q.HEAD,))):
        int8 = q.quantise_detector(onnx_path, calibration, tmp_path / f"{config.name}.onnx", config,
                                   allow_slow=True, caps=NO_VNNI)
        errors[config.name] = _relative_error(model, int8, x)
    assert errors["head"] <= errors["all"] * 1.05


def test_calibration_refuses_empty_wrong_and_heldout_inputs(tiny, tmp_path: Path) -> None:
    _, onnx_path, calibration = tiny
    config = q.QuantConfig("c")
    with pytest.raises(ValueError, match="calibration: expected at least one training image"):
        q.quantise_detector(onnx_path, [], tmp_path / "q.onnx", config, allow_slow=True, caps=NO_VNNI)
    with pytest.raises(ValueError, match=r"calibration\[0\]: shape"):
        q.quantise_detector(onnx_path, [np.zeros((3, 100, 100), np.float32)], tmp_path / "q.onnx", config,
                            allow_slow=True, caps=NO_VNNI)
    with pytest.raises(ValueError, match=r"outside \[0, 1\]"):
        q.check_calibration([np.full((3, SIZE, SIZE), 255, np.float32)], (SIZE, SIZE))
    heldout = {q.input_digest(calibration[2])}
    with pytest.raises(ValueError, match=r"calibration\[2\]: a held-out image"):
        q.quantise_detector(onnx_path, calibration, tmp_path / "q.onnx", config, heldout_digests=heldout,
                            allow_slow=True, caps=NO_VNNI)
    assert not (tmp_path / "q.onnx").exists()
    kept = q.check_calibration(calibration, (SIZE, SIZE), heldout_digests={q.input_digest(calibration[0] * 0.5)})
    assert len(kept) == 4


def test_int8_is_refused_without_vnni_unless_forced(tiny, tmp_path: Path) -> None:
    _, onnx_path, calibration = tiny
    with pytest.raises(ex.Int8Unsupported):
        q.quantise_detector(onnx_path, calibration, tmp_path / "q.onnx", q.QuantConfig("c"), caps=NO_VNNI)


def test_the_ranges_cache_is_written_and_reused(tiny, tmp_path: Path) -> None:
    _, onnx_path, calibration = tiny
    cache = tmp_path / "ranges.json"
    first = q.quantise_detector(onnx_path, calibration, tmp_path / "a.onnx", q.QuantConfig("a"), allow_slow=True,
                                caps=NO_VNNI, ranges_cache=cache)
    assert cache.is_file()
    other = [np.zeros((3, SIZE, SIZE), np.float32)]  # would give other ranges if the cache were not read
    second = q.quantise_detector(onnx_path, other, tmp_path / "b.onnx", q.QuantConfig("b"), allow_slow=True,
                                 caps=NO_VNNI, ranges_cache=cache)
    x = calibration[1][None]
    a = ex.OnnxDetector(first, "onnxruntime", threads=1).raw(x)
    b = ex.OnnxDetector(second, "onnxruntime", threads=1).raw(x)
    np.testing.assert_array_equal(a, b)


def test_config_checks_name_the_field() -> None:
    with pytest.raises(ValueError, match="calibration = 'kl'"):
        q.QuantConfig("x", calibration="kl")
    with pytest.raises(ValueError, match="percentile"):
        q.QuantConfig("x", calibration="percentile", percentile=50.0)
    with pytest.raises(ValueError, match="exclude"):
        q.QuantConfig("x", exclude="head")  # type: ignore[arg-type]
    assert "percentile 99.99" in q.QuantConfig("x", calibration="percentile", percentile=99.99).describe()


def _bench():
    spec = importlib.util.spec_from_file_location("bench_int8", paths.REPO_ROOT / "benchmarks" /
                                                  "bench_grasp_int8_accuracy.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules[spec.name]
    return module


def test_the_selection_prefers_agreement_then_accuracy_then_order() -> None:
    choose = _bench().choose

    def result(agreement: float, change: float) -> dict:
        return {"top1_agreement": agreement, "by_threshold": {"25": {"change_points": change}}}

    assert choose({"a": result(0.90, 0.0), "b": result(0.95, -2.0)}) == "b"
    assert choose({"a": result(0.95, -2.0), "b": result(0.95, 0.0)}) == "b"
    assert choose({"a": result(0.95, 0.0), "b": result(0.95, 0.0)}) == "a"
    with pytest.raises(ValueError, match="selection"):
        choose({})


def test_heldout_images_of_an_object_the_training_set_holds_are_removed_by_geometry(tmp_path: Path) -> None:
    """Procedural families repeat names across seeds (``bottle_bottle_0000`` in both datasets is two
    objects), so the held-out filter compares geometry: a name match is kept, a geometry match removed."""
    bench = _bench()
    part = {"shape": "box", "size": [0.01, 0.02, 0.03], "xyz": [0.0, 0.0, 0.0], "rpy": [0.0, 0.0, 0.0]}
    other = {**part, "size": [0.01, 0.02, 0.04]}

    def dataset(root: Path, scenes: list[tuple[int, str, dict]]):
        root.mkdir()
        (root / "scenes.jsonl").write_text("".join(
            json.dumps({"image_id": i, "object": {"name": name, "parts": [geometry]}}) + "\n"
            for i, name, geometry in scenes))

        class Sample:
            def __init__(self, image_id: int, name: str) -> None:
                self.image_id, self.object_name = image_id, name

        class Dataset(list):
            pass

        data = Dataset(Sample(i, name) for i, name, _ in scenes)
        data.root = root
        return data

    training = dataset(tmp_path / "train", [(100, "bottle_bottle_0000", part)])
    heldout = dataset(tmp_path / "heldout", [(100, "bottle_bottle_0000", other), (101, "cup_cup_0003", part),
                                             (102, "bottle_bottle_0001", other)])
    seen = bench.training_sources(training)
    assert seen == {bench.object_geometry({"parts": [part]})}
    assert bench.heldout_indices(heldout, seen) == [0, 2]  # same name, other geometry: kept; same geometry: out
    (tmp_path / "heldout" / "scenes.jsonl").write_text('{"image_id": 100, "object": {"name": "x"}}\n')
    with pytest.raises(ValueError, match="scenes.jsonl:1"):
        bench.heldout_indices(heldout, seen)
