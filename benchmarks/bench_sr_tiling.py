"""Peak memory and time of tiled x2 inference with EDSR-PP at default width on DIV2K-sized images.

EDSR-PP ("thesis" variant) with the EDSR-baseline width, 16 residual blocks x 64 channels, random weights
(speed and memory do not depend on them), through :func:`graspsr_lib.sr.tiling.upscale_image` at its
defaults (tile 128, overlap 16 LR px) on synthetic uint8 images:

* ``2040x1356``: an input of the DIV2K HR size (output 4080 x 2712), the brief's case;
* ``1020x678``: the last x2 module of an EMBSR chain on DIV2K (output 2040 x 1356).

Each case runs in a fresh subprocess with ``--threads`` torch threads (default 2), so its peak resident
set size (``ru_maxrss``, which counts torch's native allocations unlike ``tracemalloc``) belongs to that
case alone. Roofline (issue 16): after the peak is read, each case also counts the network FLOPs of its
tiles (:func:`graspsr_lib.common.roofline.count_flops` per tile shape) and times this CPU's fp32 limit
(best of 5 2048^2 GEMMs on the same threads), and reports ``fraction_of_limit``; the record holds the
CPU capabilities. Writes ``results/benchmarks/sr_tiling.json``; the target is a peak below 4 GB on 2 cores.

Usage: ``python benchmarks/bench_sr_tiling.py [--threads 2] [--sizes 2040x1356 1020x678]``.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from datetime import datetime, timezone
from typing import Any

from graspsr_lib import paths
from graspsr_lib.common import provenance
from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.cpu import cpu_capabilities

SCRIPT = paths.REPO_ROOT / "benchmarks" / "bench_sr_tiling.py"
OUTPUT = paths.RESULTS_DIR / "benchmarks" / "sr_tiling.json"
TARGET_PEAK_RSS_MB = 4096.0
NETWORK = {"name": "edsr_pp", "scale": 2, "n_resblocks": 16, "n_feats": 64, "variant": "thesis"}
TILE, OVERLAP = 128, 16


def measure(width: int, height: int, threads: int) -> dict[str, Any]:
    """One case, in this process: build the model and image, then time one tiled x2 inference."""
    import numpy as np
    import psutil
    import torch

    from graspsr_lib.sr.networks import count_parameters, edsr_pp
    from graspsr_lib.sr.tiling import tile_spans, upscale_image

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = edsr_pp(
        2, n_resblocks=NETWORK["n_resblocks"], n_feats=NETWORK["n_feats"], variant=NETWORK["variant"]
    ).eval()
    image = np.random.default_rng(0).integers(0, 256, (height, width, 3), dtype=np.uint8)
    process = psutil.Process()
    rss_before_mb = process.memory_info().rss / 2**20
    start = time.perf_counter()
    output = upscale_image(model, image, scale=2, tile=TILE, overlap=OVERLAP)
    seconds = time.perf_counter() - start
    tiles = len(tile_spans(height, tile=TILE, overlap=OVERLAP)) * len(
        tile_spans(width, tile=TILE, overlap=OVERLAP)
    )
    output_mp = output.shape[0] * output.shape[1] / 1e6
    peak_rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # before the FLOP count and limit
    from collections import Counter

    from graspsr_lib.common.roofline import fraction_of_limit, gemm_limit_gflops
    from graspsr_lib.common.roofline import count_flops as network_flops

    shapes = Counter((hs[1] - hs[0], ws[1] - ws[0]) for hs in tile_spans(height, tile=TILE, overlap=OVERLAP)
                     for ws in tile_spans(width, tile=TILE, overlap=OVERLAP))
    flops = sum(n * network_flops(model, torch.rand(1, 3, h, w)) for (h, w), n in shapes.items())
    limit = gemm_limit_gflops("fp32", threads)
    return {
        "input_wxh": [width, height],
        "output_wxh": [output.shape[1], output.shape[0]],
        "tile": TILE,
        "overlap": OVERLAP,
        "tiles": tiles,
        "threads": torch.get_num_threads(),
        "parameters": count_parameters(model),
        "seconds": round(seconds, 3),
        "ms_per_output_megapixel": round(1000 * seconds / output_mp, 1),
        "rss_before_inference_mb": round(rss_before_mb, 1),
        "rss_after_inference_mb": round(process.memory_info().rss / 2**20, 1),
        "peak_rss_mb": round(peak_rss_mb, 1),
        "gflop": flops / 1e9,
        "limit_fp32": limit,
        "fraction_of_limit": fraction_of_limit(flops, seconds, limit["limit_gflops"]),
    }


def run_case(width: int, height: int, threads: int) -> dict[str, Any]:
    """:func:`measure` in a fresh interpreter with ``threads`` OpenMP threads; its JSON line back."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    command = [sys.executable, str(SCRIPT), "--child", f"{width}x{height}", "--threads", str(threads)]
    done = subprocess.run(command, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"benchmark case {width}x{height} failed ({done.returncode}):\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def parse_size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT, e.g. 2040x1356, got {text!r}") from None
    return width, height


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--sizes", type=parse_size, nargs="+", default=[(2040, 1356), (1020, 678)])
    parser.add_argument("--child", type=parse_size, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        print(json.dumps(measure(*args.child, args.threads)))
        return
    load_before = os.getloadavg()[0]
    cases = []
    for width, height in args.sizes:
        case = run_case(width, height, args.threads)
        case["within_target"] = case["peak_rss_mb"] <= TARGET_PEAK_RSS_MB
        print(json.dumps(case))
        cases.append(case)
    import torch  # noqa: F401  (so that provenance.machine() records torch's facts)

    report = {
        "benchmark": "sr_tiling",
        "description": "tiled x2 inference (upscale_image, no self-ensemble), random weights, uint8 in and out",
        "network": NETWORK,
        "target_peak_rss_mb": TARGET_PEAK_RSS_MB,
        "cases": cases,
        "roofline_note": "fraction_of_limit = the tiles' network FLOPs (2 x multiply-adds of the convolutions, "
        "graspsr_lib.common.roofline.FLOP_CONVENTION) / seconds / the fp32 GEMM limit on the same threads",
        "cpu_capabilities": cpu_capabilities().as_record(),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "machine": provenance.machine(),
        "packages": provenance.package_versions(("torch", "numpy")),
        "git": provenance.git_state(),
    }
    write_benchmark("sr_tiling", report)
    print(f"wrote {paths.display_path(OUTPUT)}")


if __name__ == "__main__":
    main()
