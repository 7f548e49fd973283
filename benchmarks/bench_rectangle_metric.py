"""Time the exact Jaccard index and the rectangle metric on overlapping Cornell-like pairs within 30 degrees.

Every pair overlaps and passes the angle test, so no shortcut can skip the polygon geometry. Writes
``results/benchmarks/rectangle_metric.json``: pairs per second (from the fastest and the median of the
repeats) for ``jaccard`` and for ``rectangle_metric`` with one and with five ground truths per image,
with the mix, numpy version, CPU count, load average, platform, the CPU capabilities and this machine's
fp32 GEMM limit (context: the metric has no network FLOPs). ``compiled`` times today's numpy functions and the
compiled ones (:mod:`graspsr_lib.grasp.metric_compiled`, numba) interleaved in this process after a JIT
warm-up, on the benchmark mix and on a hard mix (:func:`graspsr_lib.grasp.metric_mixes.hard_mix`: angle
rejects, disjoint, zero-area, identical, touching, exact-threshold pairs), with the booleans compared;
the JIT compile time is measured in fresh subprocesses with an empty numba cache. ``--before COMMIT`` adds an interleaved
before/after comparison of ``rectangle_metric`` (one ground truth per image) against that commit
(``graspsr_lib.common.speed.compare_commits``, fresh subprocesses, wall and CPU time).
Run: ``.venv/bin/python benchmarks/bench_rectangle_metric.py [--pairs N] [--repeats R] [--before 2bcd763]``.
"""
from __future__ import annotations

import argparse
import importlib.metadata
import os
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Callable

import numpy as np
import numba

from graspsr_lib.grasp.metric import rectangle_metric
from graspsr_lib.grasp.rectangles import angle_difference, corners_to_grasp, grasp_to_corners, jaccard
from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.provenance import machine
from graspsr_lib.common.roofline import limit_context
from graspsr_lib.common.speed import compare_commits
from graspsr_lib.grasp.metric_compiled import rectangle_metric_compiled, rectangle_metric_flat
from graspsr_lib.grasp.metric_mixes import HARD_MIX, grasps, hard_mix, near
from graspsr_lib.grasp.overlap_kernel import jaccard_compiled
from graspsr_lib.paths import REPO_ROOT

TARGET_PAIRS_PER_S = 1_000_000
"""Issue 16: at least 1 M pairs/s for rectangle_metric with one ground truth per image (was 100 k)."""

# Setup and statement of the before/after comparison: the benchmark mix, built with either version.
COMPARE_SETUP = """
import numpy as np
from graspsr_lib.grasp.metric import rectangle_metric
from graspsr_lib.grasp.rectangles import corners_to_grasp, grasp_to_corners
rng = np.random.default_rng(0)
n = {pairs}
truths = grasp_to_corners(np.stack([rng.uniform(100, 540, n), rng.uniform(100, 380, n), rng.uniform(0, np.pi, n),
                                    rng.uniform(20, 100, n), rng.uniform(10, 50, n)], axis=-1))
near = corners_to_grasp(truths)
radius = 5.0 * np.sqrt(rng.uniform(0, 1, n))
direction = rng.uniform(0, 2 * np.pi, n)
near[:, 0] += radius * np.cos(direction)
near[:, 1] += radius * np.sin(direction)
near[:, 2] += np.deg2rad(rng.uniform(-29, 29, n))
near[:, 3:] *= rng.uniform(0.8, 1.25, (n, 2))
predictions = grasp_to_corners(near)
one_each = [truth[None] for truth in truths]
"""
COMPARE_STATEMENT = "rectangle_metric(predictions, one_each)"
MIX = {
    "ground_truth": "centre uniform in [100, 540] x [100, 380] px (a 640x480 image), theta uniform in [0, pi), "
    "opening w uniform in [20, 100] px, plate h uniform in [10, 50] px (Cornell openings are about 12-97 px, "
    "plates 8-50 px)",
    "prediction": "its ground truth with the centre moved uniformly within a 5 px disc, theta turned by a "
    "uniform angle in (-29, 29) degrees, w and h each scaled by a uniform factor in [0.8, 1.25]",
    "five_ground_truths_per_image": "the prediction drawn like a ground truth above, and five ground truths "
    "drawn from it the way a prediction is drawn from its ground truth (same pair statistics, 5 pairs per image)",
    "consequence": "every pair overlaps (centres at most 5 px apart, half a plate is at least 4 px) and is "
    "within 29 degrees, so the angle test skips no Jaccard computation",
}


def _timed(call: Callable[[], np.ndarray], n_pairs: int, repeats: int) -> dict[str, float]:
    """Wall and process CPU time of ``call`` (after one warm-up call) over ``repeats`` calls."""
    call()
    seconds, cpu_seconds = [], []
    for _ in range(repeats):
        start, cpu_start = time.perf_counter(), time.process_time()
        call()
        seconds.append(time.perf_counter() - start)
        cpu_seconds.append(time.process_time() - cpu_start)
    return {
        "seconds_min": min(seconds),
        "seconds_median": statistics.median(seconds),
        "pairs_per_s": n_pairs / min(seconds),
        "pairs_per_s_median": n_pairs / statistics.median(seconds),
        "cpu_seconds_min": min(cpu_seconds),
        "pairs_per_cpu_s": n_pairs / min(cpu_seconds),
    }


def _interleaved(calls: dict[str, Callable[[], np.ndarray]], n_pairs: int, repeats: int) -> dict[str, dict]:
    """:func:`_timed` of every call in ``calls``, round-robin within each repeat (the same machine load for
    all), after one warm-up call each."""
    for call in calls.values():
        call()
    seconds: dict[str, list[float]] = {name: [] for name in calls}
    cpu_seconds: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, call in calls.items():
            start, cpu_start = time.perf_counter(), time.process_time()
            call()
            seconds[name].append(time.perf_counter() - start)
            cpu_seconds[name].append(time.process_time() - cpu_start)
    return {name: {"seconds_min": min(seconds[name]), "seconds_median": statistics.median(seconds[name]),
                   "pairs_per_s": n_pairs / min(seconds[name]),
                   "pairs_per_s_median": n_pairs / statistics.median(seconds[name]),
                   "cpu_seconds_min": min(cpu_seconds[name]),
                   "cpu_seconds_median": statistics.median(cpu_seconds[name]),
                   "pairs_per_cpu_s": n_pairs / min(cpu_seconds[name]),
                   "pairs_per_cpu_s_median": n_pairs / statistics.median(cpu_seconds[name])} for name in calls}


JIT_PROBE = """
import time
start, cpu_start = time.perf_counter(), time.process_time()
import numpy as np
from graspsr_lib.grasp.metric_compiled import rectangle_metric_compiled
from graspsr_lib.grasp.overlap_kernel import jaccard_compiled
from graspsr_lib.paths import REPO_ROOT
square = np.array([[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]])
rectangle_metric_compiled(square, [square]); jaccard_compiled(square, square)
print(time.perf_counter() - start, time.process_time() - cpu_start)
"""


def _first_call_seconds(cache_dir: str | None) -> dict[str, float]:
    """Wall and CPU seconds of importing the compiled modules and calling them once, in a fresh process;
    ``cache_dir``: an empty numba cache (so the kernels are compiled) or ``None`` (the cache beside the
    modules, filled by this benchmark's own warm-up)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO_ROOT), os.environ.get("PYTHONPATH")])))
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    result = subprocess.run([sys.executable, "-c", JIT_PROBE], env=env, capture_output=True, text=True, check=True)
    wall, cpu = map(float, result.stdout.split())
    return {"wall_s": wall, "cpu_s": cpu}


def _compiled_record(args: argparse.Namespace, n: int, predictions: np.ndarray, truths: np.ndarray) -> dict:
    """Today's functions and the compiled ones, interleaved, on the benchmark mix and the hard mix."""
    with tempfile.TemporaryDirectory() as empty_cache:
        jit = {"compile_and_first_call_empty_cache": _first_call_seconds(empty_cache),
               "first_call_cached": _first_call_seconds(None)}
    hard_predictions, hard_truths = hard_mix(np.random.default_rng(args.seed + 1), n)
    mixes = {}
    for label, (p, t) in {"benchmark_mix": (predictions, truths), "hard_mix": (hard_predictions, hard_truths)}.items():
        one_each, offsets = [truth[None] for truth in t], np.arange(n + 1)
        timings = _interleaved({
            "numpy_rectangle_metric": lambda: rectangle_metric(p, one_each),
            "compiled_rectangle_metric": lambda: rectangle_metric_compiled(p, one_each),
            "compiled_rectangle_metric_flat": lambda: rectangle_metric_flat(p, t, offsets),
            "numpy_jaccard": lambda: jaccard(p, t),
            "compiled_jaccard": lambda: jaccard_compiled(p, t),
        }, n, args.repeats)
        expected = rectangle_metric(p, one_each)
        scores, compiled_scores = jaccard(p, t), jaccard_compiled(p, t)
        mixes[label] = {
            "timings": timings,
            "identical_booleans": int((rectangle_metric_compiled(p, one_each) == expected).sum()),
            "identical_booleans_flat": int((rectangle_metric_flat(p, t, offsets) == expected).sum()),
            "pairs": n,
            "fraction_correct_at_25": float(expected.mean()),
            "jaccard_max_abs_difference": float(np.abs(scores - compiled_scores).max()),
            "jaccard_bit_identical": int((scores == compiled_scores).sum()),
            "speedup_cpu_rectangle_metric": timings["numpy_rectangle_metric"]["cpu_seconds_min"]
            / timings["compiled_rectangle_metric"]["cpu_seconds_min"],
        }
    headline = mixes["benchmark_mix"]["timings"]["compiled_rectangle_metric"]
    flat = mixes["benchmark_mix"]["timings"]["compiled_rectangle_metric_flat"]
    return {
        "what": "graspsr_lib.grasp.metric_compiled.rectangle_metric_compiled (numba kernel, per-image lists as "
        "rectangle_metric takes them) and rectangle_metric_flat (concatenated ground truths with offsets), one "
        "ground truth per image, against today's rectangle_metric, interleaved round-robin in this process",
        "hard_mix": HARD_MIX,
        "mixes": mixes,
        "jit": jit,
        "pairs_per_s": headline["pairs_per_s"],
        "pairs_per_cpu_s": headline["pairs_per_cpu_s"],
        "meets_target": headline["pairs_per_s"] >= TARGET_PAIRS_PER_S,
        "meets_target_cpu": headline["pairs_per_cpu_s"] >= TARGET_PAIRS_PER_S,
        "meets_target_flat": flat["pairs_per_s"] >= TARGET_PAIRS_PER_S,
        "meets_target_flat_cpu": flat["pairs_per_cpu_s"] >= TARGET_PAIRS_PER_S,
        "numba_threads": numba.get_num_threads(),
        "threads_note": "the compiled pair loops run over numba's threads (numba.prange), so their process CPU time "
        "sums the threads: pairs_per_cpu_s is the work per CPU second, pairs_per_s (wall) the throughput",
        "numba": importlib.metadata.version("numba"),
        "llvmlite": importlib.metadata.version("llvmlite"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=200_000, help="prediction/ground-truth pairs per call")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--before", default=None, help="also compare against this commit, interleaved")
    parser.add_argument("--rounds", type=int, default=8, help="rounds of the before/after comparison")
    args = parser.parse_args()
    if args.pairs < 5 or args.repeats < 1:
        parser.error("--pairs must be at least 5 and --repeats at least 1")
    rng = np.random.default_rng(args.seed)
    n = args.pairs - args.pairs % 5

    truths = grasp_to_corners(grasps(rng, n))
    predictions = grasp_to_corners(near(rng, corners_to_grasp(truths)))
    one_each = [truth[None] for truth in truths]
    centre = grasps(rng, n // 5)
    grouped_predictions = grasp_to_corners(centre)
    grouped = grasp_to_corners(np.stack([near(rng, centre) for _ in range(5)], axis=1))  # (n / 5, 5, 4, 2)
    five_each = list(grouped)

    angles = angle_difference(corners_to_grasp(predictions)[:, 2], corners_to_grasp(truths)[:, 2])
    scores = jaccard(predictions, truths)
    grouped_scores = jaccard(grouped_predictions[:, None], grouped)
    grouped_angles = angle_difference(
        corners_to_grasp(grouped_predictions)[:, None, 2], corners_to_grasp(grouped)[..., 2]
    )
    load_before = os.getloadavg()
    cases = {
        "jaccard": _timed(lambda: jaccard(predictions, truths), n, args.repeats),
        "rectangle_metric_one_ground_truth_per_image": _timed(
            lambda: rectangle_metric(predictions, one_each), n, args.repeats
        ),
        "rectangle_metric_five_ground_truths_per_image": _timed(
            lambda: rectangle_metric(grouped_predictions, five_each), n, args.repeats
        ),
    }
    compiled = _compiled_record(args, n, predictions, truths)
    load_after = os.getloadavg()
    headline = cases["rectangle_metric_one_ground_truth_per_image"]["pairs_per_s"]
    comparison = None
    if args.before:
        comparison = compare_commits(args.before, COMPARE_STATEMENT, setup=COMPARE_SETUP.format(pairs=n),
                                     rounds=args.rounds, threads=1, repeats=3, warmup=1)
        comparison["pairs"] = n
    record = {
        "what": "graspsr_lib.grasp rectangle protocol: exact polygon Jaccard of (N, 4, 2) corner pairs and "
        "rectangle_metric (angle < 30 deg and Jaccard > 0.25), wall time per call, single process",
        "pairs_per_s": headline,
        "pairs_per_s_note": "today's rectangle_metric with one ground truth per image, wall time of the fastest "
        "repeat; pairs_per_cpu_s (process CPU time) is less sensitive to other load on a shared machine",
        "target_pairs_per_s": TARGET_PAIRS_PER_S,
        "meets_target": compiled["meets_target"],
        "meets_target_note": "by rectangle_metric_compiled (compiled.pairs_per_s, wall time of the fastest repeat, "
        "the measure pairs_per_s uses); compiled.meets_target_cpu from process CPU time, the one to read on a "
        "shared machine",
        "compiled": compiled,
        "n_pairs": n,
        "repeats": args.repeats,
        "seed": args.seed,
        "mix": MIX,
        "mix_check": {
            "max_angle_difference_deg": float(np.rad2deg(max(angles.max(), grouped_angles.max()))),
            "min_jaccard": float(min(scores.min(), grouped_scores.min())),
            "fraction_within_30_deg": float(np.mean(angles < np.deg2rad(30))),
            "jaccard_quantiles_5_50_95": [float(q) for q in np.quantile(scores, [0.05, 0.5, 0.95])],
            "fraction_correct_at_25": float(np.mean(scores > 0.25)),
        },
        "cases": cases,
        "before_after": comparison,
        "before_after_note": "rectangle_metric on the mix above, one ground truth per image, before (the commit "
        "named) against this tree, interleaved rounds of fresh subprocesses on 1 thread; summary of wall time, "
        "cpu_summary of process CPU time (the one to read on a shared machine)",
        "roofline": limit_context("fp32", threads=1),
        "numpy": np.__version__,
        "cpu_count": os.cpu_count(),
        "cpu_affinity": len(os.sched_getaffinity(0)),
        "load_average_1min_before_after": [load_before[0], load_after[0]],
        "platform": machine()["platform"],
        "machine": machine(),
    }
    out = write_benchmark("rectangle_metric", record)
    for name, timing in cases.items():
        print(
            f"{name:>46}: {timing['pairs_per_s']:>10,.0f} pairs/s (median {timing['pairs_per_s_median']:,.0f}; "
            f"{timing['pairs_per_cpu_s']:,.0f} per CPU second)"
        )
    for label, mix in compiled["mixes"].items():
        for name, timing in mix["timings"].items():
            print(f"{label:>13} {name:>32}: {timing['pairs_per_s']:>10,.0f} pairs/s, "
                  f"{timing['pairs_per_cpu_s']:,.0f} per CPU second")
        print(f"{label:>13} identical booleans {mix['identical_booleans']} / {mix['pairs']} "
              f"(flat {mix['identical_booleans_flat']}), Jaccard max difference {mix['jaccard_max_abs_difference']:.2g}")
    print(f"JIT: {compiled['jit']}")
    print(f"target {TARGET_PAIRS_PER_S:,} pairs/s: {'met' if record['meets_target'] else 'NOT met'} (wall), "
          f"{'met' if compiled['meets_target_cpu'] else 'NOT met'} (CPU time); "
          f"load average {load_before[0]:.1f} -> {load_after[0]:.1f} on {os.cpu_count()} CPUs")
    if comparison is not None:
        for label, key in (("wall", "summary"), ("CPU", "cpu_summary")):
            summary = comparison[key]
            print(f"before/after ({label} time, {comparison['rounds']} rounds): speed-up of medians "
                  f"{summary['speedup_of_medians']:.2f}x, {summary['verdict']}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
