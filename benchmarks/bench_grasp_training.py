"""Training throughput of the grasp detector (images per second) against the pre-issue code, interleaved.

Writes ``results/benchmarks/grasp_training.json``: for each case (backbone, input size and offset as the
Table 2.1 rows use them, at the default profile's widths: Darknet-19 0.25, ResNet-50 0.125, AlexNet 0.25) and
precision (fp32, bf16 autocast), the training images per second of this tree and of ``--before`` (default
``a0bc012``, main before issue 11's training work), timed by :func:`graspsr_lib.common.speed.compare_commits`:
alternating rounds of fresh subprocesses, the same statement against both versions' library, the same threads.

The statement is one epoch of the training code's own loop, ``graspsr_lib.grasp.training._epoch``, over
``--images`` synthetic 640 x 480 images held in memory (bars with six grasps each; speed does not depend on
pixel values): augmentation, network input, target encoding, loss, forward, backward and the optimiser
step, everything of a training step but reading the files. Each version uses its own optimiser: this tree's
``make_optimizer`` (fused Adam) where it exists, else the plain Adam of the earlier code.

The record also holds the CPU capabilities, the load average before and after every case (the machine may be
shared: then read ``cpu_summary``, process CPU time, beside the wall time), the network's FLOPs per image
(forward, :func:`graspsr_lib.common.roofline.count_flops`) and this CPU's fp32 GEMM limit.

Run: ``.venv/bin/python benchmarks/bench_grasp_training.py [--cases darknet19-360 ...] [--precisions fp32 bf16]
[--rounds 3] [--images 8] [--threads 2]``; all cases and both precisions by default.
"""
from __future__ import annotations

import argparse
import os
from typing import Any

from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.cpu import cpu_capabilities
from graspsr_lib.common.provenance import package_versions
from graspsr_lib.common.speed import compare_commits

NAME = "grasp_training"
BEFORE = "a0bc012"
"""main before issue 11's training-throughput work (the pre-issue training-step path)."""
CASES: dict[str, tuple[str, int, bool, float]] = {
    "darknet19-360": ("darknet19", 360, True, 0.25),
    "darknet19-224": ("darknet19", 224, True, 0.25),
    "resnet50-360": ("resnet50", 360, True, 0.125),
    "alexnet-360": ("alexnet", 360, True, 0.25),
    "alexnet-224-no-offset": ("alexnet", 224, False, 0.25),
}
"""Case -> (backbone, input size, offset, default-profile width)."""
PRECISIONS = ("fp32", "bf16")

SETUP = """
import math
import cv2
import numpy as np
import torch
from graspsr_lib.common.distributed import context
from graspsr_lib.grasp import training as T
from graspsr_lib.grasp.rectangles import grasp_to_corners
rng = np.random.default_rng(0)
images = []
for i in range({images}):
    rgb = (rng.random((480, 640, 3)) * 50).astype(np.uint8)
    grasps = []
    for _ in range(6):
        cx, cy, theta = 320 + rng.uniform(-120, 120), 240 + rng.uniform(-120, 120), rng.uniform(0, math.pi)
        bar = grasp_to_corners(np.array([cx, cy, theta + math.pi / 2, 110.0, 30.0]))
        cv2.fillPoly(rgb, [np.round(bar - 0.5).astype(np.int32)], (230, 200, 60))
        grasps.append([cx, cy, theta, 60.0, 24.0])
    images.append(T.LoadedImage(i, i, rgb, np.ones((480, 640), np.float32), grasp_to_corners(np.array(grasps)),
                                np.zeros((0, 4, 2))))
spec = T.DetectorSpec({backbone!r}, {size}, offset={offset}, channels="rgb", width_mult={width})
config = T.TrainConfig(epochs=1, batch_size={batch}, bf16={bf16}, channels_last=True, seed=0)
model = spec.build(0).to(memory_format=torch.channels_last)
if hasattr(T, "make_optimizer"):
    optimizer = T.make_optimizer(model, config)
else:
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
ctx = context()
"""
STATEMENT = "T._epoch(model, optimizer, images, spec, config, 0, False, ctx)"


def network_flops(backbone: str, size: int, offset: bool, width: float) -> int:
    """Forward FLOPs of one image (2 x multiply-adds of the convolutions)."""
    import torch

    from graspsr_lib.common.roofline import count_flops
    from graspsr_lib.grasp.detector import build_detector

    model = build_detector(backbone, input_size=size, width_mult=width, offset=offset)
    return int(count_flops(model, torch.rand(1, 3, size, size)))


def images_per_second(times_s: list[float], n_images: int) -> list[float]:
    """Images per second of every round (``n_images`` per timed epoch)."""
    return [n_images / t for t in times_s]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=BEFORE)
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--precisions", nargs="+", default=list(PRECISIONS), choices=list(PRECISIONS))
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--images", type=int, default=8, help="training images per timed epoch")
    parser.add_argument("--batch", type=int, default=8, help="images per step (the default profile's 8)")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    args = parser.parse_args()
    cases: dict[str, Any] = {}
    for case in args.cases:
        backbone, size, offset, width = CASES[case]
        flops = network_flops(backbone, size, offset, width)
        for precision in args.precisions:
            setup = SETUP.format(images=args.images, backbone=backbone, size=size, offset=offset, width=width,
                                 batch=args.batch, bf16=precision == "bf16")
            result = compare_commits(args.before, STATEMENT, setup=setup, rounds=args.rounds, threads=args.threads,
                                     repeats=1, warmup=1, timeout_s=3600.0)
            rates = {v: images_per_second(result["times"][f"{v}_s"], args.images) for v in ("before", "after")}
            ratio = result["summary"]["ratio_after_over_before"]["of_medians"]
            cases[f"{case} {precision}"] = {
                "backbone": backbone, "input_size": size, "offset": offset, "width_mult": width,
                "precision": precision, "batch_size": args.batch, "images_per_epoch": args.images,
                "forward_gflops_per_image": flops / 1e9,
                "images_per_s": rates, "speedup_after_over_before": 1.0 / ratio if ratio else None,
                "comparison": result}
            print(f"{case} {precision}: before {rates['before']} img/s, after {rates['after']} img/s, "
                  f"speed-up {1.0 / ratio:.2f}x (medians, wall); load {result['load_average_1min_before_after']}",
                  flush=True)
    fastest_before: dict[str, Any] = {}
    for case in args.cases:
        measured = {p: cases[f"{case} {p}"] for p in args.precisions if f"{case} {p}" in cases}
        best_before = max(measured, key=lambda p: min(measured[p]["images_per_s"]["before"]))
        best_after = max(measured, key=lambda p: min(measured[p]["images_per_s"]["after"]))
        before_rate = min(measured[best_before]["images_per_s"]["before"])
        after_rate = min(measured[best_after]["images_per_s"]["after"])
        fastest_before[case] = {
            "before_fastest_precision": best_before, "after_fastest_precision": best_after,
            "before_images_per_s_median": _median(measured[best_before]["images_per_s"]["before"]),
            "after_images_per_s_median": _median(measured[best_after]["images_per_s"]["after"]),
            "speedup_of_medians": _median(measured[best_after]["images_per_s"]["after"])
            / _median(measured[best_before]["images_per_s"]["before"]),
            "worst_round_before_images_per_s": before_rate, "worst_round_after_images_per_s": after_rate,
            "precisions_measured": list(measured)}
    record = {
        "what": "grasp-detector training throughput (images/s) of this tree against the pre-issue code, per backbone, "
                "input size and precision; one training epoch of graspsr_lib.grasp.training._epoch per timed run",
        "before_ref": args.before, "threads": args.threads, "rounds": args.rounds,
        "against_fastest_precision": fastest_before,
        "target": "issue 11: >= 3x the images/s of the pre-issue code at its fastest precision, Darknet-19 360 at the "
                  "default width",
        "machine_note": args.note,
        "cpu_capabilities": cpu_capabilities().as_record(), "packages": package_versions(),
        "cases": cases,
    }
    print(f"wrote {write_benchmark(NAME, record)}")


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else 0.5 * (ordered[mid - 1] + ordered[mid])


if __name__ == "__main__":
    main()
