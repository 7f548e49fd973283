"""CPU cost of the families labelling (4-12 mm clearance, 3 centre draws) against the earlier one (6-16 mm,
1 draw), interleaved in one process on the same objects and views, so that the machine's load affects both
alike (issue 12, item 6: the 20-minute budget).

Renders and labels view 0 of the first ``--objects`` objects of the default pool with each labelling in
turn (:func:`graspsr_lib.robot.rendered_views.render_object_views`, nothing cached), records the CPU
seconds of this process per view (dropped views included: they cost time too) and their ratio.
Writes ``results/benchmarks/labelling_cost.json``.
Run: ``.venv/bin/python benchmarks/bench_labelling_cost.py [--objects 3]``.
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np

from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.robot import dataset_objects, labeller, rendered_dataset
from graspsr_lib.robot.rendered_views import render_object_views


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=3)
    args = parser.parse_args()
    default = rendered_dataset.RenderedDatasetParams.default()
    arms = {"families labelling (4-12 mm, 3 draws)": default,
            "earlier labelling (6-16 mm, 1 draw)": replace(default, labelling=labeller.LabellerConfig(clearance_m=(0.006, 0.016)))}
    pool = dataset_objects.dataset_pool("families", default.n_objects, default.seed)[: args.objects]
    cpu = {name: [] for name in arms}
    kept = {name: 0 for name in arms}
    load = [os.getloadavg()]
    for obj in pool:
        for name, params in arms.items():
            start = time.process_time()
            result = render_object_views(params, obj, 1)
            cpu[name].append(time.process_time() - start)
            kept[name] += len(result.views)
    load.append(os.getloadavg())
    names = list(arms)
    record = {"objects": [o.name for o in pool], "cpu_seconds_per_view": cpu, "kept_views": kept,
              "mean_cpu_seconds": {k: float(np.mean(v)) for k, v in cpu.items()},
              "ratio_new_over_earlier": float(np.sum(cpu[names[0]]) / np.sum(cpu[names[1]])),
              "load_average_before_after": load,
              "note": "CPU seconds of this process; the machine was shared (load averages recorded)"}
    print(write_benchmark("labelling_cost", record))
    print(record["mean_cpu_seconds"], record["ratio_new_over_earlier"], kept)


if __name__ == "__main__":
    main()
