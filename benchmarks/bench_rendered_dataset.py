"""Build the rendered Cornell-format dataset of a profile, time it, and measure its label quality.

Writes ``results/benchmarks/rendered_dataset.json`` (one entry per profile, others kept): build wall time
and time per image, the labelling time per view in one worker, counts and exclusions, the label-quality
figures of :func:`graspsr_lib.robot.label_quality.label_quality` on a random sample of images (perturbation
seeds never used in labelling), and the opening-width distribution beside the real Cornell subset's.
The dataset is named by its cache key (kind, short digest, full digest; :func:`rendered_dataset.dataset_key`),
never by a path outside the repository.
The labeller was tuned on pools drawn with seeds 1 and 3, not on the profiles' seed 0.
Run: ``.venv/bin/python benchmarks/bench_rendered_dataset.py [--profile smoke|default|paper] [--workers 2]
[--quality-images 100] [--force]``.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from graspsr_lib import paths
from graspsr_lib.common.roofline import limit_context
from graspsr_lib.grasp.cornell import load_cornell
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.common.provenance import machine
from graspsr_lib.robot import label_quality, rendered_dataset

BUDGET_S = {"smoke": 120.0, "default": 900.0}
"""Build-time budgets of issue 3 on 2 cores."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", choices=("smoke", "default", "paper"), default="smoke")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--quality-images", type=int, default=100, help="images re-executed for the quality check")
    parser.add_argument("--force", action="store_true", help="rebuild even when the dataset is cached")
    args = parser.parse_args()

    params = getattr(rendered_dataset.RenderedDatasetParams, args.profile)()
    key = rendered_dataset.dataset_key(params)
    cached = rendered_dataset.is_built(params) and not args.force
    load_before = os.getloadavg()
    started = time.perf_counter()
    root = rendered_dataset.build_rendered_dataset(params, workers=args.workers, force=args.force)
    wall = time.perf_counter() - started
    build = label_quality.build_figures(root)
    ids = load_cornell(root).image_ids
    sample = np.random.default_rng(2024).choice(ids, size=min(args.quality_images, len(ids)), replace=False)
    quality = label_quality.label_quality(root, image_ids=sorted(int(i) for i in sample))
    roots = {"rendered": root}
    reference = paths.reference_dir()
    if reference is not None and (reference / "cornell").is_dir():
        roots["cornell (shared subset)"] = reference / "cornell"
    widths = label_quality.opening_width_table(roots)

    record = {
        "profile": args.profile,
        "cache_key": {"kind": key.kind, "short": key.short, "digest": key.digest},
        "this_call_wall_s": wall,
        "built_in_this_call": not cached,
        "build": build,
        "budget_s": BUDGET_S.get(args.profile),
        "within_budget": (build["build_seconds_wall"] <= BUDGET_S[args.profile]) if args.profile in BUDGET_S else None,
        "label_quality": quality,
        "opening_width_px": widths.to_dict(orient="records"),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "notes": "build_seconds_wall is the build's own wall time (in the manifest); seconds_per_image_one_core "
        "is the mean wall time of one view inside one worker (scene, drop, render, labelling, writing); on a "
        "shared machine both include waiting for the CPU, see the load averages",
        "roofline": limit_context("fp32", threads=1),
        "roofline_note": "context only (rendering has no network FLOPs): this CPU's capabilities and fp32 GEMM limit",
        "machine": machine(),
    }
    out = paths.RESULTS_DIR / "benchmarks" / "rendered_dataset.json"
    existing = json.loads(out.read_text()) if out.is_file() else {}
    existing.setdefault("profiles", {})[args.profile] = record
    atomic_write_text(out, json.dumps(existing, indent=2, default=float) + "\n")
    print(json.dumps({k: record[k] for k in ("profile", "build", "within_budget")}, indent=2, default=float))
    print(json.dumps({k: quality[k] for k in ("positive_hold_rate", "negative_hold_rate", "negatives_crossing_mask",
                                              "positives_per_image", "passes")}, indent=2))
    print(widths.round(1).to_string())


if __name__ == "__main__":
    main()
