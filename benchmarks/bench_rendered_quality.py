"""Label quality, opening widths and render time of the default (``families``) generator on a small set.

Builds (or finds in the cache) a small rendered dataset with the default generator and labelling (``--objects``
objects, every family present, one view each, ``--clutter`` clutter scenes), re-executes every label under
perturbation (:func:`graspsr_lib.robot.label_quality.label_quality`, seeds never used in labelling; the hold
rates with Wilson 95% intervals), puts the positives' opening widths beside the real subset's (quartiles and
the Wasserstein-1 distance in pixels) on its tuning half (where the labelling was chosen), its report half
and all 49 images (:mod:`graspsr_lib.grasp.real_halves`), and estimates
the default dataset's build time on 2 cores from the CPU seconds per image measured here:
``(555 * cpu_per_image + 30 * cpu_per_clutter_image) / 2``. CPU seconds, not wall seconds, because the
machine is shared (the load averages are recorded).

Writes ``results/benchmarks/rendered_dataset_quality.json`` (:func:`graspsr_lib.common.benchmarks.write_benchmark`).
Run: ``.venv/bin/python benchmarks/bench_rendered_quality.py [--objects 28] [--clutter 2] [--workers 2]``.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from dataclasses import asdict, replace

import numpy as np
from scipy.stats import wasserstein_distance

from graspsr_lib import paths
from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.grasp import real_halves
from graspsr_lib.grasp.cornell import load_cornell, opening_widths_px
from graspsr_lib.robot import label_quality, rendered_dataset

BUDGET_S = 1200.0
"""Issue 12: the default dataset within 20 minutes on 2 cores."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=28)
    parser.add_argument("--clutter", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--root", help="measure this built root instead of building (its manifest gives the times)")
    parser.add_argument("--clutter-cpu-seconds", type=float,
                        help="CPU seconds per clutter image for the estimate when the root has no clutter scene "
                             "(recorded as taken from an earlier measurement)")
    args = parser.parse_args()

    default = rendered_dataset.RenderedDatasetParams.default()
    params = replace(default, n_objects=args.objects, images_per_object=1.0, n_clutter_images=args.clutter)
    load_before = os.getloadavg()
    started = time.perf_counter()
    root = Path(args.root) if args.root else rendered_dataset.build_rendered_dataset(params, workers=args.workers)
    wall = None if args.root else time.perf_counter() - started
    build = label_quality.build_figures(root)
    clutter_cpu = build["cpu_seconds_per_clutter_image"]
    if not np.isfinite(clutter_cpu or np.nan) and args.clutter_cpu_seconds is not None:
        clutter_cpu = args.clutter_cpu_seconds
    quality = label_quality.label_quality(root)
    roots = {"rendered (families)": root}
    reference = paths.reference_dir()
    real = reference / "cornell" if reference is not None else None
    if real is not None and real.is_dir():
        roots["cornell (shared subset)"] = real
    widths = label_quality.opening_width_table(roots)
    distance = None
    ours = label_quality.opening_widths(root)["positives"]
    by_half = {"rendered (families)": real_halves.width_quartiles(ours)}
    if len(roots) == 2:
        dataset = load_cornell(real)
        for half in ("tuning", "report", "all"):
            ids = set(real_halves.half_image_ids(dataset, half))
            theirs = np.concatenate([opening_widths_px(s.positives) for s in dataset if s.image_id in ids and len(s.positives)])
            by_half[f"cornell {half}"] = {**real_halves.width_quartiles(theirs),
                                          "wasserstein_px_to_rendered": float(wasserstein_distance(ours, theirs))}
        distance = by_half["cornell all"]["wasserstein_px_to_rendered"]
    checks = quality["hold_intervals"]
    images = sum(default.views_per_object())
    estimate = (images * build["cpu_seconds_per_image"]
                + default.n_clutter_images * np.nan_to_num(clutter_cpu)) / 2
    if args.root:
        key_record = {"manifest": rendered_dataset.read_manifest(root)["cache_key"]}
    else:
        key = rendered_dataset.dataset_key(params)
        key_record = {"kind": key.kind, "short": key.short, "digest": key.digest}
    record = {
        "generator": params.generator,
        "root": paths.display_path(root),
        "clutter_cpu_seconds_per_image_used": clutter_cpu,
        "clutter_cpu_seconds_source": "this root" if clutter_cpu == build["cpu_seconds_per_clutter_image"]
                                      else "--clutter-cpu-seconds (an earlier measurement)",
        "params": asdict(params),
        "cache_key": key_record,
        "this_call_wall_s": wall,
        "build": build,
        "label_quality": quality,
        "hold_rates_wilson": checks,
        "opening_width_px": widths.to_dict(orient="records"),
        "positive_opening_width_px_by_real_half": by_half,
        "opening_width_wasserstein_px": distance,
        "default_estimate": {
            "images": images, "clutter_images": default.n_clutter_images,
            "cpu_seconds_2_cores": float(estimate), "budget_s": BUDGET_S, "within_budget": bool(estimate <= BUDGET_S),
            "formula": "(images * cpu_seconds_per_image + clutter_images * cpu_seconds_per_clutter_image) / 2",
        },
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
    }
    out = write_benchmark("rendered_dataset_quality", record)
    print(out)
    print({k: quality[k] for k in ("images", "positive_hold_rate", "negative_hold_rate", "positives_per_image", "passes")})
    print(widths.round(1).to_string())
    print({k: {q: round(v, 1) for q, v in d.items()} for k, d in by_half.items()}, checks)
    print(record["default_estimate"], "opening-width W1 (px):", distance)


if __name__ == "__main__":
    main()
