"""Time MATLAB-compatible bicubic imresize on a 2K RGB image (DIV2K size 2040x1356).

Writes ``results/benchmarks/matlab_bicubic.json``: seconds per call (min and median of repeats) for
down x2, down x4, up x2 in float and down x2 on the uint8 (per-pass rounding) path, with the image
size, thread counts and platform. Run: ``.venv/bin/python benchmarks/bench_matlab_bicubic.py``.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from typing import Callable

import numpy as np
from threadpoolctl import threadpool_info

from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.provenance import machine, package_versions
from graspsr_lib.sr.resize import imresize, imresize_uint8

HEIGHT, WIDTH = 1356, 2040


def _timed(call: Callable[[], np.ndarray], repeats: int) -> dict[str, float | list[int]]:
    call()
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = call()
        seconds.append(time.perf_counter() - start)
    return {
        "seconds_min": min(seconds),
        "seconds_median": statistics.median(seconds),
        "output_shape": list(result.shape),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    image = np.random.default_rng(0).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    cases: dict[str, Callable[[], np.ndarray]] = {
        "down_x2_float": lambda: imresize(image, 0.5),
        "down_x4_float": lambda: imresize(image, 0.25),
        "up_x2_float": lambda: imresize(image, 2.0),
        "down_x2_uint8_per_pass": lambda: imresize_uint8(image, 0.5),
    }
    timings = {name: _timed(call, args.repeats) for name, call in cases.items()}
    record = {
        "what": "graspsr_lib.sr.resize MATLAB-compatible bicubic (antialiased), one call, input uint8",
        "input_shape": [HEIGHT, WIDTH, 3],
        "repeats": args.repeats,
        "timings": timings,
        "threads": {
            "cpu_count": os.cpu_count(),
            "affinity": len(os.sched_getaffinity(0)),
            "blas": [
                {"api": pool.get("internal_api"), "num_threads": pool.get("num_threads")}
                for pool in threadpool_info()
            ],
            "note": "the sparse weight-matrix products run on one thread",
        },
        "machine": machine(),
        "packages": {k: v for k, v in package_versions().items() if k in ("numpy", "scipy")},
    }
    out = write_benchmark("matlab_bicubic", record)
    for name, timing in timings.items():
        print(f"{name:>24}: {timing['seconds_min']:.3f} s (median {timing['seconds_median']:.3f} s)")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
