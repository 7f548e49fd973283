"""Side by side: torch eager, torch best, ONNX Runtime and OpenVINO for the detector and the SR networks.

Cases (batch 1, random weights where the speed does not depend on them):

* Darknet-19 detector at full width and at the default profile's width 0.25, 360x360 and 224x224 input
  (forward pass only: the decoding is the same numpy / torch post-processing for every runtime);
* EDSR x2 (baseline: 16 residual blocks, 64 features) and EDSR-PP x2 (the thesis configuration) modules on
  a ``--sr-side`` square LR input (64 by default);
* the committed EMBSR x8 chain (``results/default/04_div2k_sr/embsr_weights``, when present) on a
  ``--sr-side`` LR image, with and without the 8-variant self-ensemble (whole image as one tile).

Variants: ``torch_eager`` (the eval model as loaded, fp32, contiguous), ``torch_best`` (the detector's
BN-folded channels-last copy, :func:`graspsr_lib.grasp.inference.inference_copy`; for SR the channels-last
model; bf16 weights only where :func:`graspsr_lib.common.cpu.default_precision` says bf16), ``onnxruntime``
and ``openvino`` (the exported fp32 graph, :mod:`graspsr_lib.common.onnx_runtime`, ``--threads`` threads;
OpenVINO computes in bf16 where ``default_precision`` says bf16, its session's ``precision="auto"``).
Each case times its variants in interleaved rounds (one call of each per round, ``--rounds`` rounds after a
warm-up call each), so that load on the shared machine hits all alike; medians and bests are reported,
and the ratios to the fastest torch variant.

Roofline: the limit is :func:`graspsr_lib.common.roofline.gemm_limit_gflops` (best of 5 2048^2 GEMMs in
fp32 on ``--threads`` threads); each timing is also given as ``fraction_of_limit`` (the network's FLOPs,
:func:`graspsr_lib.common.roofline.count_flops`, per second at that time, over the limit).
Writes ``results/benchmarks/inference_backends.json``.
Run: ``.venv/bin/python benchmarks/bench_inference_backends.py [--threads 2] [--rounds 5] [--sr-side 64]``.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.cpu import cpu_capabilities, default_precision
from graspsr_lib.common.onnx_runtime import OnnxSession, available_backends
from graspsr_lib.common.provenance import package_versions
from graspsr_lib.common.roofline import FLOP_CONVENTION, count_flops, gemm_limit_gflops, timing_record
from graspsr_lib.grasp.detector import build_detector
from graspsr_lib.grasp.export import export_detector
from graspsr_lib.grasp.inference import inference_copy

ONNX_RUNTIMES = ("onnxruntime", "openvino")


def interleaved(calls: dict[str, Callable[[], Any]], rounds: int) -> dict[str, list[float]]:
    """Seconds of each call over ``rounds`` interleaved rounds, after one warm-up call of each."""
    for call in calls.values():
        call()
    seconds: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(rounds):
        for name, call in calls.items():
            start = time.perf_counter()
            call()
            seconds[name].append(time.perf_counter() - start)
    return seconds


def summarise(seconds: dict[str, list[float]], flops: int, limit: dict[str, Any]) -> dict[str, Any]:
    """Median / best ms of each variant, its roofline figures at the best time, and ratios to torch."""
    out: dict[str, Any] = {"gflop": flops / 1e9, "variants": {}}
    for name, values in seconds.items():
        best = min(values)
        out["variants"][name] = {"median_ms": 1000 * statistics.median(values), "best_ms": 1000 * best,
                                 "all_ms": [1000 * v for v in values],
                                 "at_best": timing_record(flops, best, limit),
                                 "at_median": timing_record(flops, statistics.median(values), limit)}
    torch_names = [n for n in seconds if n.startswith("torch")]
    fastest_torch = min(torch_names, key=lambda n: statistics.median(seconds[n]))
    out["fastest_torch"] = fastest_torch
    out["fastest"] = min(seconds, key=lambda n: statistics.median(seconds[n]))
    base = statistics.median(seconds[fastest_torch])
    out["speedup_vs_fastest_torch_median"] = {n: base / statistics.median(v) for n, v in seconds.items()}
    return out


def onnx_calls(path: Path, x: np.ndarray, threads: int) -> dict[str, Callable[[], Any]]:
    """One call per available ONNX runtime running ``path`` on ``x``."""
    calls = {}
    for backend in ONNX_RUNTIMES:
        if backend in available_backends():
            session = OnnxSession(path, backend, threads=threads, precision="auto")
            calls[backend] = (lambda s=session: s.run(x))
    return calls


def detector_case(width: float, size: int, threads: int, rounds: int, folder: Path) -> dict[str, Any]:
    """Darknet-19 at ``width`` and ``size``: the four variants."""
    torch.manual_seed(0)
    model = build_detector("darknet19", input_size=size, width_mult=width).eval()
    x = torch.rand(1, 3, size, size)
    bf16 = default_precision() == "bf16"
    best = inference_copy(model, bf16=bf16, channels_last=True)
    x_last = x.contiguous(memory_format=torch.channels_last).to(torch.bfloat16 if bf16 else torch.float32)
    path = export_detector(model, folder / f"darknet19_w{width}_{size}.onnx").onnx

    def eager() -> None:
        with torch.no_grad():
            model(x)

    def fast() -> None:
        with torch.no_grad():
            best(x_last)

    calls = {"torch_eager": eager, "torch_best": fast, **onnx_calls(path, x.numpy(), threads)}
    return {"network": f"darknet19 width {width}", "input": [1, 3, size, size],
            "torch_best": f"BN folded, channels-last, {'bf16' if bf16 else 'fp32'} weights",
            **summarise(interleaved(calls, rounds), count_flops(model, x), LIMIT)}


def sr_network_case(name: str, network: torch.nn.Module, side: int, threads: int, rounds: int,
                    folder: Path) -> dict[str, Any]:
    """One SR module's network on a ``side`` square LR input."""
    from graspsr_lib.sr.export import export_sr_network

    network = network.eval()
    x = torch.rand(1, 3, side, side)
    try:
        path = export_sr_network(network, folder / f"{name}.onnx")
        dynamic = True
    except Exception:  # noqa: BLE001 - EDSR-PP: fixed-size graph
        path = export_sr_network(network, folder / f"{name}_{side}.onnx", shape=(side, side))
        dynamic = False
    last = x.contiguous(memory_format=torch.channels_last)
    network_last = __import__("copy").deepcopy(network).to(memory_format=torch.channels_last)

    def eager() -> None:
        with torch.no_grad():
            network(x)

    def fast() -> None:
        with torch.no_grad():
            network_last(last)

    calls = {"torch_eager": eager, "torch_best": fast, **onnx_calls(path, x.numpy(), threads)}
    return {"network": name, "input": [1, 3, side, side], "onnx_dynamic_size": dynamic,
            "torch_best": "channels-last fp32",
            **summarise(interleaved(calls, rounds), count_flops(network, x), LIMIT)}


def chain_case(side: int, threads: int, rounds: int, folder: Path, self_ensemble: bool) -> dict[str, Any] | None:
    """The committed EMBSR x8 chain on a ``side`` square LR image, one tile, torch vs the runtimes."""
    from graspsr_lib.sr.embsr import run_chain
    from graspsr_lib.sr.export import onnx_chain
    from graspsr_lib.sr.upscale import load_trained_chain

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chain, _ = load_trained_chain(8, self_ensemble=self_ensemble)
    except FileNotFoundError as error:
        return {"skipped": str(error)}
    image = (np.random.default_rng(0).random((side, side, 3)) * 255).astype(np.uint8)
    tile = 8 * side
    versions = {"torch_eager": chain, **{b: onnx_chain(chain, b, folder / "x8", threads=threads)
                                          for b in ONNX_RUNTIMES if b in available_backends()}}
    calls = {name: (lambda c=c: run_chain(c, image, tile=tile, overlap=0)) for name, c in versions.items()}
    flops, h = 0, side
    for _, module in chain.modules:
        flops += count_flops(module.model, torch.rand(1, 3, h, h)) * (8 if self_ensemble else 1)
        h *= module.config.scale
    return {"network": f"{chain.name} ({', '.join(chain.module_names)})", "input": [side, side, 3],
            "self_ensemble": self_ensemble, "tiling": "none (one tile)",
            **summarise(interleaved(calls, rounds), flops, LIMIT)}


BACKEND_PACKAGES = ("torch", "onnx", "onnxruntime", "openvino")
"""The export and runtime packages the timings depend on (pinned in environment.txt), recorded with them."""
LIMIT: dict[str, Any] = {}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--sr-side", type=int, default=64)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    from graspsr_lib.sr.networks import build_network

    LIMIT.update(gemm_limit_gflops("fp32", threads=args.threads))
    start = time.time()
    cases: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="bench_backends_") as tmp:
        folder = Path(tmp)
        for width in (1.0, 0.25):
            for size in (360, 224):
                cases[f"darknet19_w{width}_{size}"] = detector_case(width, size, args.threads, args.rounds, folder)
                print(f"darknet19 w{width} {size}: " + ", ".join(
                    f"{n} {v['median_ms']:.1f} ms" for n, v in cases[f"darknet19_w{width}_{size}"]["variants"].items()),
                    flush=True)
        torch.manual_seed(0)
        sr_rounds = max(3, args.rounds - 2)
        cases["edsr_x2"] = sr_network_case("edsr_x2", build_network("edsr", scale=2), args.sr_side, args.threads,
                                           sr_rounds, folder)
        cases["edsr_pp_x2"] = sr_network_case("edsr_pp_x2", build_network("edsr_pp", scale=2), args.sr_side,
                                              args.threads, sr_rounds, folder)
        for se in (False, True):
            cases[f"embsr_x8_chain{'_self_ensemble' if se else ''}"] = chain_case(
                args.sr_side, args.threads, 3 if not se else 2, folder, se)
        for name in ("edsr_x2", "edsr_pp_x2", "embsr_x8_chain", "embsr_x8_chain_self_ensemble"):
            variants = cases[name].get("variants", {})
            print(f"{name}: " + ", ".join(f"{n} {v['median_ms']:.1f} ms" for n, v in variants.items()), flush=True)
    target = cases["darknet19_w1.0_360"]
    best_fp32 = min((n for n in target["variants"] if not n.startswith("torch")),
                    key=lambda n: target["variants"][n]["median_ms"])
    record = {
        "what": __doc__.split("\n\n")[0],
        "threads": args.threads, "rounds": args.rounds, "sr_side": args.sr_side,
        "cpu_capabilities": cpu_capabilities().as_record(),
        "default_precision": default_precision(),
        "limit": LIMIT, "flop_convention": FLOP_CONVENTION,
        "backend_versions": package_versions(BACKEND_PACKAGES),
        "cases": cases,
        "acceptance_darknet19_full_360": {
            "best_onnx_runtime": best_fp32,
            "best_onnx_fraction_of_limit_at_best": target["variants"][best_fp32]["at_best"]["fraction_of_limit"],
            "within_1_5x_of_limit_at_best": target["variants"][best_fp32]["at_best"]["fraction_of_limit"] >= 1 / 1.5,
            "faster_than_fastest_torch_median": target["variants"][best_fp32]["median_ms"]
            < target["variants"][target["fastest_torch"]]["median_ms"],
            "native_bf16_or_int8_here": cpu_capabilities().native_bf16 or cpu_capabilities().avx512_vnni,
        },
        "wall_s": time.time() - start,
    }
    print(write_benchmark("inference_backends", record))


if __name__ == "__main__":
    main()
