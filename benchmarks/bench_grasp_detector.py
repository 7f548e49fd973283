"""Latency of the FCNN grasp detector per 360x360 frame on this CPU, batch 1, every backbone at full width.

For AlexNet, Darknet-19 and ResNet-50 (random weights: speed does not depend on them) at width 1.0,
offset with 7 anchors and 18 angle classes, the warm time per frame of the forward pass, decoding and
top-1 selection (:func:`graspsr_lib.grasp.inference.latency_ms`) in six modes: fp32, fp32
channels-last, bf16 autocast, bf16 autocast channels-last, and the inference copy
(:func:`graspsr_lib.grasp.inference.inference_copy`: batch norm folded, channels-last) in fp32 and in bf16
weights.
FLOPs per frame are counted with ``torch.utils.flop_counter.FlopCounterMode`` (2 per multiply-add;
convolutions only, decoding is not counted) and give the achieved GFLOP/s. For Darknet-19 the fastest
mode's time is split into trunk, detection layers (neck, passthrough, fuse), output layer and decoding,
and ``torch.profiler`` lists the operators that dominate in eager fp32 and in the fastest mode.
Darknet-19 at widths 0.5 and 0.25 (the CPU profiles' territory) is timed in the inference-copy mode of
the precision this CPU should use (``--precision auto``: bf16 only with native bf16, see
:func:`graspsr_lib.common.cpu.default_precision`; emulated bf16 on AVX-512 is several times slower).
Target: Darknet-19 at full width at most 40 ms per frame on 2 cores.

The accuracy change from bf16 needs a trained detector and at least 500 evaluation images: it is measured by
``benchmarks/bench_grasp_bf16_accuracy.py`` (results/benchmarks/grasp_bf16_accuracy.json) and recorded here as
not run. The machine may be shared: the load average before and
after is recorded, and process CPU time per frame (all threads) is reported beside wall time.

Roofline (issue 16): the record holds this CPU's capabilities and its limit, the best of 5 2048^2 GEMMs
in fp32 and in bf16 on ``--threads`` threads (:func:`graspsr_lib.common.roofline.gemm_limit_gflops`),
and every timing also as ``fraction_of_limit``: the network's FLOPs per second at that time over the
limit of the mode's precision (bf16 modes against the bf16 limit, the others against fp32), so
figures from different machines compare.
Writes ``results/benchmarks/grasp_detector.json``.
Run: ``.venv/bin/python benchmarks/bench_grasp_detector.py [--threads 2] [--repeats 5] [--warmup 1]
[--precision auto|bf16|fp32]``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from contextlib import nullcontext
from datetime import datetime, timezone
from typing import Any, Callable

import torch
from torch.profiler import ProfilerActivity, profile
from torch.utils.flop_counter import FlopCounterMode

from graspsr_lib import paths
from graspsr_lib.grasp.backbones import BACKBONES, space_to_depth
from graspsr_lib.grasp.detector import GraspDetector, build_detector, weight_size_mb
from graspsr_lib.grasp.inference import inference_copy, latency_ms
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.common.cpu import cpu_capabilities, default_precision
from graspsr_lib.common.provenance import machine, package_versions
from graspsr_lib.common.roofline import FLOP_CONVENTION, fraction_of_limit, gemm_limit_gflops

OUTPUT = paths.RESULTS_DIR / "benchmarks" / "grasp_detector.json"
INPUT_SIZE = (360, 360)
TARGET_MS = 40.0
TARGET_BACKBONE = "darknet19"
NARROWER_WIDTHS = (0.5, 0.25)
"""Darknet-19 widths also timed (CPU profiles), in the mode :data:`NARROWER_MODES` gives the precision."""
NARROWER_MODES: dict[str, str] = {"bf16": "folded_bf16_weights_channels_last", "fp32": "folded_fp32_channels_last"}
MODES: dict[str, dict[str, bool]] = {
    "fp32": {"channels_last": False, "bf16": False, "folded": False},
    "fp32_channels_last": {"channels_last": True, "bf16": False, "folded": False},
    "bf16_autocast": {"channels_last": False, "bf16": True, "folded": False},
    "bf16_autocast_channels_last": {"channels_last": True, "bf16": True, "folded": False},
    "folded_fp32_channels_last": {"channels_last": True, "bf16": False, "folded": True},
    "folded_bf16_weights_channels_last": {"channels_last": True, "bf16": True, "folded": True},
}


def _with_roofline(timing: dict[str, Any], flops: int, limits: dict[str, dict[str, Any]], bf16: bool) -> None:
    """Add the mode's precision, its limit and ``fraction_of_limit`` (median and fastest repeat) to ``timing``."""
    precision = "bf16" if bf16 else "fp32"
    limit = limits[precision]["limit_gflops"]
    timing["roofline_precision"] = precision
    timing["limit_gflops"] = limit
    timing["fraction_of_limit"] = fraction_of_limit(flops, timing["median_ms"] / 1000.0, limit)
    timing["fraction_of_limit_best"] = fraction_of_limit(flops, timing["min_ms"] / 1000.0, limit)


def count_flops(model: GraspDetector) -> dict[str, Any]:
    """FLOPs of one fp32 forward pass of a 360x360 frame, total and per top-level part."""
    x = torch.rand(1, 3, *INPUT_SIZE)
    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        model(x)
    per_module = counter.get_flop_counts()
    parts = {
        name: int(sum(per_module.get(f"GraspDetector.{name}", {}).values()))
        for name in ("features.trunk", "features.neck", "features.passthrough", "features.fuse", "detection")
    }
    return {"total": int(counter.get_total_flops()), "by_part": parts}


def _time(call: Callable[[], Any], repeats: int, warmup: int) -> dict[str, float]:
    for _ in range(warmup):
        call()
    wall, cpu = [], []
    for _ in range(repeats):
        start, cpu_start = time.perf_counter(), time.process_time()
        call()
        wall.append(1000.0 * (time.perf_counter() - start))
        cpu.append(1000.0 * (time.process_time() - cpu_start))
    return {"median_ms": statistics.median(wall), "min_ms": min(wall), "cpu_ms_median": statistics.median(cpu)}


def _prepared(model: GraspDetector, mode: dict[str, bool]) -> tuple[GraspDetector, torch.Tensor, Callable[[], Any]]:
    """The module a mode times, an input frame, and the autocast context factory of the mode."""
    memory_format = torch.channels_last if mode["channels_last"] else torch.contiguous_format
    if mode["folded"]:
        module = inference_copy(model, bf16=mode["bf16"], channels_last=mode["channels_last"])
    else:
        module = model.eval().to(memory_format=memory_format)
    x = torch.rand(1, 3, *INPUT_SIZE).contiguous(memory_format=memory_format)
    autocast_on = mode["bf16"] and not mode["folded"]
    return module, x, (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if autocast_on else nullcontext


def top_ops(model: GraspDetector, mode: dict[str, bool], frames: int = 3) -> list[dict[str, Any]]:
    """The 8 operators of largest self CPU time over ``frames`` frames (forward and decoding) in ``mode``."""
    module, x, autocast = _prepared(model, mode)
    with torch.no_grad(), autocast():
        model.decode(module(x))
    with profile(activities=[ProfilerActivity.CPU]) as prof, torch.no_grad(), autocast():
        for _ in range(frames):
            model.decode(module(x))
    events = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total_us = sum(e.self_cpu_time_total for e in events)
    return [
        {"op": e.key, "self_cpu_share": e.self_cpu_time_total / total_us, "calls_per_frame": e.count / frames}
        for e in events[:8]
    ]


def darknet_stages(model: GraspDetector, mode: dict[str, bool], repeats: int, warmup: int) -> dict[str, Any]:
    """Time per frame of each stage of Darknet-19 in ``mode``."""
    module, x, autocast = _prepared(model, mode)
    features = module.features
    dtype = module.detection.weight.dtype
    with torch.no_grad(), autocast():
        normalised = ((x - module.input_mean) / module.input_std).to(dtype)
        fine, coarse = features.trunk(normalised)

        def detection_layers() -> torch.Tensor:
            return features.fuse(torch.cat([space_to_depth(features.passthrough(fine)), features.neck(coarse)], 1))

        fused = detection_layers()
        raw = module(x)

    def run(call: Callable[[], Any]) -> Callable[[], Any]:
        def wrapped() -> Any:
            with torch.no_grad(), autocast():
                return call()
        return wrapped

    stages = {
        "trunk_conv1_18": run(lambda: features.trunk(normalised)),
        "detection_layers_neck_passthrough_fuse": run(detection_layers),
        "output_layer_1x1": run(lambda: module.detection(fused)),
        "decode_and_top1": run(lambda: int(model.decode(raw).probability.argmax())),
    }
    return {name: _time(call, repeats, warmup) for name, call in stages.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--precision", choices=("auto", "bf16", "fp32"), default="auto",
                        help="precision of the narrower widths' mode (auto: bf16 only on CPUs with native bf16)")
    args = parser.parse_args()
    if args.threads < 1 or args.repeats < 1 or args.warmup < 0:
        parser.error("--threads and --repeats must be at least 1, --warmup at least 0")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    precision = default_precision() if args.precision == "auto" else args.precision
    narrower_mode = NARROWER_MODES[precision]
    limits = {precision_name: gemm_limit_gflops(precision_name, args.threads) for precision_name in ("fp32", "bf16")}
    for precision_name, limit in limits.items():
        print(f"limit {precision_name} on {args.threads} threads: {limit['limit_gflops']:.0f} GFLOP/s "
              f"(best of 5 2048^2 GEMMs)", flush=True)
    load_before = os.getloadavg()
    started = time.perf_counter()
    backbones: dict[str, Any] = {}
    for name in BACKBONES:
        model = build_detector(name, input_size=INPUT_SIZE, width_mult=1.0).eval()
        flops = count_flops(model)
        modes = {}
        for mode_name, mode in MODES.items():
            timing = latency_ms(model, INPUT_SIZE, repeats=args.repeats, warmup=args.warmup, **mode)
            timing["gflop_per_s"] = flops["total"] / (timing["median_ms"] * 1e6)
            timing["gflop_per_cpu_s"] = flops["total"] / (timing["cpu_ms_median"] * 1e6)
            _with_roofline(timing, flops["total"], limits, mode["bf16"])
            modes[mode_name] = timing
            print(f"{name:>10} {mode_name:>34}: {timing['median_ms']:8.1f} ms (min {timing['min_ms']:.1f}, CPU "
                  f"{timing['cpu_ms_median']:.1f}), {timing['gflop_per_s']:.0f} GFLOP/s", flush=True)
        best = min(modes, key=lambda m: modes[m]["median_ms"])
        backbones[name] = {
            "n_parameters": sum(p.numel() for p in model.parameters()),
            "weight_size_mb": weight_size_mb(model),
            "flops_per_frame": flops["total"],
            "gflops_per_frame": flops["total"] / 1e9,
            "flops_by_part": flops["by_part"],
            "modes": modes,
            "fastest_mode": best,
            "fastest_median_ms": modes[best]["median_ms"],
        }
        if name == TARGET_BACKBONE:
            backbones[name]["breakdown"] = {
                "mode": best,
                "stages": darknet_stages(model, MODES[best], args.repeats, args.warmup),
                "top_ops_by_self_cpu_time": {m: top_ops(model, MODES[m]) for m in dict.fromkeys(["fp32", best])},
            }
        del model
    narrower = {}
    for width in NARROWER_WIDTHS:
        model = build_detector(TARGET_BACKBONE, input_size=INPUT_SIZE, width_mult=width).eval()
        flops = count_flops(model)["total"]
        timing = latency_ms(model, INPUT_SIZE, repeats=args.repeats, warmup=args.warmup, **MODES[narrower_mode])
        narrower[str(width)] = {
            "flops_per_frame": flops,
            "weight_size_mb": weight_size_mb(model),
            **timing,
            "gflop_per_s": flops / (timing["median_ms"] * 1e6),
        }
        _with_roofline(narrower[str(width)], flops, limits, MODES[narrower_mode]["bf16"])
        print(f"{TARGET_BACKBONE} width {width} {narrower_mode}: {timing['median_ms']:.1f} ms "
              f"(CPU {timing['cpu_ms_median']:.1f})", flush=True)
    load_after = os.getloadavg()
    target = backbones[TARGET_BACKBONE]
    met = target["fastest_median_ms"] <= TARGET_MS
    stages = target["breakdown"]["stages"]
    dominant = max(stages, key=lambda s: stages[s]["median_ms"])
    record = {
        "what": "FCNN grasp detector, one 360x360 frame, batch 1, warm: forward + decode + top-1, wall time per frame "
        "(median of the repeats) and process CPU time per frame; random weights, full width, offset with 7 anchors, "
        "18 angle classes",
        "input_size": list(INPUT_SIZE),
        "threads": args.threads,
        "repeats": args.repeats,
        "warmup": args.warmup,
        "flops_note": "torch.utils.flop_counter.FlopCounterMode on the fp32 forward pass: 2 FLOPs per multiply-add of "
        "convolutions; decoding (sigmoid/exp/softmax) and pooling are not counted",
        "roofline": {"limits": limits, "flop_convention": FLOP_CONVENTION,
                     "note": "fraction_of_limit = network FLOPs / time / limit of the mode's precision on the same "
                     "threads; the FLOPs here are FlopCounterMode's (2 per multiply-add of convolutions), the same "
                     "convention as graspsr_lib.common.roofline.count_flops"},
        "backbones": backbones,
        "darknet19_narrower_widths": {"mode": narrower_mode, "precision": precision,
                                      "precision_chosen_by": "--precision" if args.precision != "auto"
                                      else "graspsr_lib.common.cpu.default_precision (native bf16 or not)",
                                      "widths": narrower},
        "target": {
            "backbone": TARGET_BACKBONE,
            "max_ms_per_frame": TARGET_MS,
            "cores": args.threads,
            "measured_ms": target["fastest_median_ms"],
            "mode": target["fastest_mode"],
            "met": met,
            "dominant_stage": dominant,
            "dominant_stage_share": stages[dominant]["median_ms"] / sum(s["median_ms"] for s in stages.values()),
            "dominant_ops_in_fastest_mode": target["breakdown"]["top_ops_by_self_cpu_time"][target["fastest_mode"]][:3],
            "cpu_ms_per_frame_fastest_mode": target["modes"][target["fastest_mode"]]["cpu_ms_median"],
            "cpu_ms_per_thread_fastest_mode": target["modes"][target["fastest_mode"]]["cpu_ms_median"] / args.threads,
            "cpu_note": "process CPU time per frame over all threads; divided by the threads it approximates the wall "
            "time on dedicated cores when both threads stay busy (the wall time is inflated when the load average "
            "exceeds the cores)",
        },
        "bf16_accuracy_change": {
            "status": "measured elsewhere",
            "reason": "needs a trained detector evaluated on at least 500 images in fp32 and in bf16: see "
            "results/benchmarks/grasp_bf16_accuracy.json (benchmarks/bench_grasp_bf16_accuracy.py)",
        },
        "load_average_1min_before_after": [load_before[0], load_after[0]],
        "wall_s": time.perf_counter() - started,
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpu_capabilities": cpu_capabilities().as_record(),
        "packages": package_versions(("torch", "torchvision", "numpy")),
        "machine": machine(),
    }
    atomic_write_text(OUTPUT, json.dumps(record, indent=2) + "\n")
    print(
        f"target Darknet-19 <= {TARGET_MS:.0f} ms per frame on {args.threads} cores: "
        f"{'met' if met else 'NOT met'} ({target['fastest_median_ms']:.1f} ms, {target['fastest_mode']}); "
        f"dominant stage {dominant}; load average {load_before[0]:.1f} -> {load_after[0]:.1f}"
    )
    print(f"wrote {OUTPUT}")


if __name__ == "__main__":
    main()
