"""Time MATLAB-compatible bicubic imresize on a 2K RGB image (DIV2K size 2040x1356).

Writes ``results/benchmarks/matlab_bicubic.json``: seconds per call (min and median of repeats) for
down x2, down x4, up x2 in float and down x2 on the uint8 (per-pass rounding) path, with the image
size, thread counts, platform, the CPU capabilities and this machine's fp32 GEMM limit (context:
resampling has no network FLOPs). ``compiled`` times the same calls of :mod:`graspsr_lib.sr.resize_kernel`
(numba, numba's threads) interleaved with the scipy ones, checks every output bit-identical, and judges the
issue 16 targets on them. ``--before COMMIT`` adds interleaved before/after comparisons of the
down x2 float and uint8 calls against that commit (``graspsr_lib.common.speed.compare_commits``).
Run: ``.venv/bin/python benchmarks/bench_matlab_bicubic.py [--repeats R] [--before 2bcd763]``.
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
from graspsr_lib.common.roofline import limit_context
from graspsr_lib.common.speed import compare_commits
from graspsr_lib.sr.resize import imresize, imresize_uint8
from graspsr_lib.sr.resize_kernel import imresize_compiled, imresize_uint8_compiled

HEIGHT, WIDTH = 1356, 2040
TARGETS_S = {"down_x2_float": 0.08, "down_x2_uint8_per_pass": 0.12}
"""Issue 16 targets, median seconds per call (were 0.12 s and 0.21 s)."""
COMPARE_SETUP = f"""
import numpy as np
from graspsr_lib.sr.resize import imresize, imresize_uint8
image = np.random.default_rng(0).integers(0, 256, ({HEIGHT}, {WIDTH}, 3), dtype=np.uint8)
"""
COMPARE_STATEMENTS = {"down_x2_float": "imresize(image, 0.5)", "down_x2_uint8_per_pass": "imresize_uint8(image, 0.5)"}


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


def _compiled_record(image: np.ndarray, repeats: int) -> dict:
    """The scipy and the compiled calls interleaved round-robin (after one warm-up each), and whether their
    outputs are bit-identical."""
    import numba

    pairs = {
        "down_x2_float": (lambda: imresize(image, 0.5), lambda: imresize_compiled(image, 0.5)),
        "down_x4_float": (lambda: imresize(image, 0.25), lambda: imresize_compiled(image, 0.25)),
        "up_x2_float": (lambda: imresize(image, 2.0), lambda: imresize_compiled(image, 2.0)),
        "down_x2_uint8_per_pass": (lambda: imresize_uint8(image, 0.5), lambda: imresize_uint8_compiled(image, 0.5)),
    }
    identical = {}
    for name, (scipy_call, compiled_call) in pairs.items():
        a, b = scipy_call(), compiled_call()
        identical[name] = bool(a.shape == b.shape and a.dtype == b.dtype and np.array_equal(
            np.ascontiguousarray(a).view(np.uint8), np.ascontiguousarray(b).view(np.uint8)))
    seconds = {name: {"scipy": [], "compiled": []} for name in pairs}
    for _ in range(repeats):
        for name, (scipy_call, compiled_call) in pairs.items():
            for label, call in (("scipy", scipy_call), ("compiled", compiled_call)):
                start = time.perf_counter()
                call()
                seconds[name][label].append(time.perf_counter() - start)
    return {
        "what": "graspsr_lib.sr.resize_kernel (numba) against graspsr_lib.sr.resize (scipy sparse products), "
        "interleaved round-robin in this process, wall time",
        "numba_threads": numba.get_num_threads(),
        "identical": identical,
        "timings": {name: {label: {"seconds_min": min(values), "seconds_median": statistics.median(values)}
                           for label, values in by_label.items()} for name, by_label in seconds.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--before", default=None, help="also compare against this commit, interleaved")
    parser.add_argument("--rounds", type=int, default=8, help="rounds of each before/after comparison")
    args = parser.parse_args()
    image = np.random.default_rng(0).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    cases: dict[str, Callable[[], np.ndarray]] = {
        "down_x2_float": lambda: imresize(image, 0.5),
        "down_x4_float": lambda: imresize(image, 0.25),
        "up_x2_float": lambda: imresize(image, 2.0),
        "down_x2_uint8_per_pass": lambda: imresize_uint8(image, 0.5),
    }
    timings = {name: _timed(call, args.repeats) for name, call in cases.items()}
    compiled = _compiled_record(image, args.repeats)
    comparisons = None
    if args.before:
        comparisons = {name: compare_commits(args.before, statement, setup=COMPARE_SETUP, rounds=args.rounds,
                                             threads=1, repeats=5, warmup=1)
                       for name, statement in COMPARE_STATEMENTS.items()}
    targets = {name: {"target_median_s": target, "median_s": timings[name]["seconds_median"],
                      "met": timings[name]["seconds_median"] <= target,
                      "compiled_median_s": compiled["timings"][name]["compiled"]["seconds_median"],
                      "compiled_met": compiled["timings"][name]["compiled"]["seconds_median"] <= target
                      and compiled["identical"][name]} for name, target in TARGETS_S.items()}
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
        "targets": targets,
        "compiled": compiled,
        "before_after": comparisons,
        "before_after_note": "each call before (the commit named) and in this tree, interleaved rounds of fresh "
        "subprocesses on 1 thread, round time the fastest of 5; outputs are bit-identical "
        "(tests/sr/test_resize_reference.py)",
        "roofline": limit_context("fp32", threads=1),
        "machine": machine(),
        "packages": {k: v for k, v in package_versions().items() if k in ("numpy", "scipy")},
    }
    out = write_benchmark("matlab_bicubic", record)
    for name, timing in timings.items():
        print(f"{name:>24}: {timing['seconds_min']:.3f} s (median {timing['seconds_median']:.3f} s)")
    for name, pair in compiled["timings"].items():
        print(f"{name:>24}: scipy median {pair['scipy']['seconds_median']:.3f} s, compiled median "
              f"{pair['compiled']['seconds_median']:.3f} s, identical {compiled['identical'][name]}")
    for name, target in targets.items():
        print(f"target {name} <= {target['target_median_s']} s: scipy {'met' if target['met'] else 'NOT met'}, "
              f"compiled {'met' if target['compiled_met'] else 'NOT met'}")
    for name, comparison in (comparisons or {}).items():
        for label, key in (("wall", "summary"), ("CPU", "cpu_summary")):
            summary = comparison[key]
            print(f"{name} before/after ({label} time, {comparison['rounds']} rounds): speed-up of medians "
                  f"{summary['speedup_of_medians']:.2f}x, {summary['verdict']}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
