"""Before/after speed of two library kernels: an earlier commit against the working tree, interleaved.

A demonstration of :func:`graspsr_lib.common.speed.compare_commits`: the rectangle metric on 20,000
Cornell-like prediction/ground-truth pairs (``graspsr_lib.grasp.metric.rectangle_metric``) and the
MATLAB-compatible bicubic downscale x2 of a 2040x1356 RGB image (``graspsr_lib.sr.resize.imresize``), each
timed against ``--before`` (default ``ed8f6b5``, the commit before issue 10's work) in a temporary git
worktree and against this working tree, in alternating rounds, one fresh subprocess per version and round.
The record also lists which files of each kernel's import closure differ between the two versions: where
none does, the ratio should be 1 within its spread, which checks the harness itself. The record holds this
CPU's capabilities and fp32 GEMM limit (``roofline``, context: no network FLOPs here).

Writes ``results/benchmarks/before_after_example.json``. About a minute on 2 cores.
Run: ``.venv/bin/python benchmarks/bench_before_after.py [--before REF] [--rounds 6] [--threads 1]``.
"""
from __future__ import annotations

import argparse
import subprocess
from typing import Any

from graspsr_lib import paths
from graspsr_lib.common.fingerprint import import_closure, module_path
from graspsr_lib.common.roofline import limit_context
from graspsr_lib.common.speed import compare_commits, resolve_commit, write_comparison

NAME = "before_after_example"
DEFAULT_BEFORE = "ed8f6b5"
PAIRS = 20_000

CASES: dict[str, dict[str, Any]] = {
    "rectangle_metric_20k_pairs": {
        "module": "graspsr_lib.grasp.metric",
        "setup": f"""
import numpy as np
from graspsr_lib.grasp.metric import rectangle_metric
from graspsr_lib.grasp.rectangles import grasp_to_corners
rng = np.random.default_rng(0)
n = {PAIRS}
truth = np.stack([rng.uniform(100, 540, n), rng.uniform(100, 380, n), rng.uniform(0, np.pi, n),
                  rng.uniform(20, 100, n), rng.uniform(10, 50, n)], axis=-1)
near = truth.copy()
near[:, :2] += rng.uniform(-3, 3, (n, 2))
near[:, 2] += np.deg2rad(rng.uniform(-25, 25, n))
near[:, 3:] *= rng.uniform(0.8, 1.25, (n, 2))
predictions = grasp_to_corners(near)
truths = [corners[None] for corners in grasp_to_corners(truth)]
""",
        "statement": "rectangle_metric(predictions, truths)",
        "what": f"rectangle_metric of {PAIRS} overlapping pairs within 25 degrees, one ground truth per image",
    },
    "matlab_bicubic_down_x2_2040x1356": {
        "module": "graspsr_lib.sr.resize",
        "setup": """
import numpy as np
from graspsr_lib.sr.resize import imresize
image = np.random.default_rng(0).integers(0, 256, (1356, 2040, 3), dtype=np.uint8)
""",
        "statement": "imresize(image, 0.5)",
        "what": "MATLAB-compatible bicubic imresize x0.5 of a uint8 2040x1356 RGB image (float output)",
    },
}


def changed_files(before_commit: str, module: str) -> list[str]:
    """Repository-relative files of ``module``'s import closure that differ between ``before_commit`` and
    the working tree (``git diff``; files new since then count as changed)."""
    files = [module_path(name) for name in import_closure([module])]
    relative = [path.relative_to(paths.REPO_ROOT).as_posix() for path in files if path is not None]
    done = subprocess.run(["git", "-C", str(paths.REPO_ROOT), "diff", "--name-only", before_commit, "--", *relative],
                          capture_output=True, text=True, check=True, timeout=60)
    listed = set(done.stdout.split())
    new = [name for name in relative if subprocess.run(
        ["git", "-C", str(paths.REPO_ROOT), "cat-file", "-e", f"{before_commit}:{name}"],
        capture_output=True, timeout=60).returncode != 0]
    return sorted(listed | set(new))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=DEFAULT_BEFORE, help=f"earlier commit or ref (default {DEFAULT_BEFORE})")
    parser.add_argument("--rounds", type=int, default=6)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.rounds < 1 or args.threads < 1:
        parser.error("--rounds and --threads must be at least 1")
    before_commit = resolve_commit(paths.REPO_ROOT, args.before)
    cases: dict[str, Any] = {}
    for name, case in CASES.items():
        result = compare_commits(args.before, case["statement"], setup=case["setup"], rounds=args.rounds,
                                 threads=args.threads, repeats=3, warmup=1, seed=args.seed)
        changed = changed_files(before_commit, case["module"])
        cases[name] = {"case": case["what"], "timed_module": case["module"],
                       "import_closure_files_changed": changed, **result}
        for label, summary in (("wall", result["summary"]), ("CPU", result["cpu_summary"])):
            if summary is None:
                continue
            ratio = summary["ratio_after_over_before"]
            print(f"{name} ({label} time): before {summary['before']['median_s'] * 1e3:.1f} ms, after "
                  f"{summary['after']['median_s'] * 1e3:.1f} ms (medians of {args.rounds} rounds); after/before "
                  f"{ratio['of_medians']:.3f} (per-round quartiles {ratio['per_round_q1']:.3f}-"
                  f"{ratio['per_round_q3']:.3f}): {summary['verdict']}", flush=True)
        print(f"{name}: {len(changed)} file(s) of its import closure changed {changed[:5]}; load average "
              f"{result['load_average_1min_before_after'][0]:.1f} -> {result['load_average_1min_before_after'][1]:.1f}")
    record = {
        "what": "demonstration of graspsr_lib.common.speed.compare_commits on two library kernels",
        "before_ref": args.before,
        "before_commit": before_commit,
        "reading": "ratio_after_over_before.of_medians < 1 means the working tree is faster; per_round_q1/q3 "
        "are the quartiles of the per-round ratios; with no change in a kernel's import closure the ratio "
        "should straddle 1. On a loaded machine (see each case's load average) read cpu_summary (process CPU "
        "time) rather than summary (wall time)",
        "cases": cases,
        "roofline": limit_context("fp32", threads=args.threads),
        "roofline_note": "context only: these kernels (polygon geometry, resampling) have no network FLOPs; "
                         "the limit (best of 5 2048^2 fp32 GEMMs on the same threads) says how fast this machine "
                         "is, so figures from different machines can be read side by side",
    }
    print(f"wrote {write_comparison(NAME, record)}")


if __name__ == "__main__":
    main()
