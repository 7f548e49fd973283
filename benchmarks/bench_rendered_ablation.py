"""Ablation of the rendered data (issue 12, item 5): textures, lighting, colour model, object families.

Five arms, each a rendered dataset of the same size and seed: ``full`` (the default renderer) and one arm
per part switched off (:data:`graspsr_lib.robot.rendered_views.ABLATIONS` through
:attr:`RenderedDatasetParams.ablate`). Each arm trains the same detector exactly as notebook 03 trains its
transfer detectors (:class:`graspsr_lib.grasp.detector_setup.DetectorSetup` with 03's parameters of a
profile: epoch chosen on held-out *rendered* objects, never on a real image) and scores it on every image
of the real subset (``../shared/data/cornell``; top-1 grasp, rectangle metric at Jaccard 25%, the thesis's
metric unchanged). Each ablated arm is compared with ``full`` image by image
(:func:`graspsr_lib.grasp.paired_comparison.paired_comparison`: both accuracies with Wilson intervals, the
difference with a bootstrap interval, the discordant counts and the exact McNemar p), on the tuning half,
the report half (:mod:`graspsr_lib.grasp.real_halves`) and all 49 images.

Differences under about 10 points cannot be resolved on 49 images (under about 25 on a half): read the
table as "which parts matter a lot", not as a ranking.

Settings (``--setting``):

* ``small``: 7 objects x 1 view per arm, no clutter, 03's ``smoke`` training (1 epoch, width 0.125): a few
  CPU minutes in all; its scores measure the pipeline, not the question (a detector trained one epoch on
  6 images scores near the trivial level whatever the data). Run it with ``--workers 1`` on a loaded
  machine (no worker start-up per arm).
* ``full``: 75 objects x 3.7 views per arm (half the default dataset), no clutter, 03's ``default``
  transfer training (5 epochs, Darknet-19 width 0.25): about 5 x (10 min render + 15-30 min training) on
  2 cores, or much less on a GPU machine.

Run: ``.venv/bin/python benchmarks/bench_rendered_ablation.py --setting full`` (writes
``results/benchmarks/rendered_ablation_full.json``; ``--setting small`` writes ``rendered_ablation_small.json``).
``--arms`` picks a subset (``full`` is always included: it is what the others are compared with).
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np
import torch

from graspsr_lib import paths
from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.grasp import real_halves
from graspsr_lib.grasp.cornell import load_cornell
from graspsr_lib.grasp.detector_setup import DetectorSetup
from graspsr_lib.grasp.experiments import OURS_360, image_outcomes
from graspsr_lib.grasp.paired_comparison import paired_comparison, smallest_resolvable_points
from graspsr_lib.grasp.training import evaluation_samples, load_images, predict_top1
from graspsr_lib.robot import rendered_dataset
from graspsr_lib.robot.rendered_views import ABLATIONS
from graspsr_lib.runner.profiles import notebook_parameters

SETTINGS = {
    "small": {"dataset": {"n_objects": 7, "images_per_object": 1.0, "n_clutter_images": 0}, "profile": "smoke"},
    "full": {"dataset": {"n_objects": 75, "images_per_object": 3.7, "n_clutter_images": 0}, "profile": "default"},
}
"""The two settings of the module docstring: dataset size per arm and the profile of 03's training."""
ARMS: dict[str, tuple[str, ...]] = {"full": (), **{f"no {part.replace('_', ' ')}": (part,) for part in ABLATIONS}}
"""Arm name -> the renderer parts it switches off."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--setting", choices=sorted(SETTINGS), default="small")
    parser.add_argument("--arms", nargs="*", choices=sorted(ARMS), default=sorted(ARMS))
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    reference = paths.reference_dir()
    real_root = reference / "cornell" if reference is not None else None
    if real_root is None or not real_root.is_dir():
        raise SystemExit("bench_rendered_ablation: the real Cornell subset (../shared/data/cornell) is absent")
    setting = SETTINGS[args.setting]
    setup = DetectorSetup.from_parameters(notebook_parameters("03_cornell_grasp_detection", setting["profile"]))
    torch.set_num_threads(max(1, os.cpu_count() or 1))
    real = load_cornell(real_root)
    real_images = load_images(real, depth=False, progress=False)
    samples = evaluation_samples(real_images, OURS_360.input_size)
    image_ids = [im.image_id for im in real_images]
    halves = {half: set(real_halves.half_image_ids(real, half)) for half in ("tuning", "report", "all")}

    arms = ["full"] + [a for a in args.arms if a != "full"]
    outcomes, described = {}, {}
    for arm in arms:
        params = replace(rendered_dataset.RenderedDatasetParams.default(), **setting["dataset"], ablate=ARMS[arm])
        started, cpu = time.perf_counter(), time.process_time()
        root = rendered_dataset.build_rendered_dataset(params, workers=args.workers, progress=False)
        rendered = load_cornell(root)
        images = dict(enumerate(load_images(rendered, depth=False, progress=False)))
        trained = setup.transfer_detector(OURS_360, rendered, images, paths.cache_dir(), progress=False)
        grasps = predict_top1(trained.model, samples, OURS_360.channels, bf16=setup.precision["bf16"])
        frame = image_outcomes(grasps, samples, image_ids)
        outcomes[arm] = frame.set_index("image_id")["correct_25"]
        described[arm] = {"ablate": list(ARMS[arm]), "dataset_key": params.cache_key(), "images": len(rendered),
                          "detector_key": trained.record.get("key"), "wall_s": time.perf_counter() - started,
                          "cpu_s_this_process": time.process_time() - cpu}
        print(arm, described[arm], f"{100 * outcomes[arm].mean():.1f}% at Jaccard 25% on {len(frame)} real images")

    comparisons = {}
    for arm in arms[1:]:
        comparisons[arm] = {}
        for half, ids in halves.items():
            chosen = [i for i in image_ids if i in ids]
            comparisons[arm][half] = paired_comparison(outcomes["full"].loc[chosen].to_numpy(bool),
                                                       outcomes[arm].loc[chosen].to_numpy(bool), seed=0)
    accuracy = {arm: {half: real_halves.proportion_record(int(outcomes[arm].loc[[i for i in image_ids if i in ids]].sum()),
                                                          len(ids)) for half, ids in halves.items()} for arm in arms}
    record = {
        "setting": args.setting,
        "setting_note": ("SMALL SETTING: measures the pipeline, not the question (see the module docstring); "
                         "run --setting full for the ablation") if args.setting == "small" else "full setting",
        "dataset": setting["dataset"], "training_profile_of_03": setting["profile"],
        "detector": OURS_360.label(), "setup": setup.as_dict(), "arms": described,
        "accuracy_at_jaccard_25": accuracy, "paired_against_full": comparisons,
        "per_image_correct_25": {arm: {int(k): bool(v) for k, v in s.items()} for arm, s in outcomes.items()},
        "resolution": {"statement": "differences under about 10 points cannot be resolved on 49 images",
                       "smallest_resolvable_points_49": smallest_resolvable_points(len(image_ids)),
                       "smallest_resolvable_points_per_half": {h: smallest_resolvable_points(len(i))
                                                               for h, i in halves.items()}},
        "real_halves": real_halves.object_halves(real.object_ids.tolist()),
        "load_average": os.getloadavg(),
    }
    out = write_benchmark(f"rendered_ablation_{args.setting}", record)
    print(out)
    for arm, by_half in comparisons.items():
        c = by_half["all"]
        print(f"{arm:16s} full {c['accuracy_a']:.1f}% vs {c['accuracy_b']:.1f}%: {c['difference_points']:+.1f} points "
              f"[{c['bootstrap_low']:+.1f}, {c['bootstrap_high']:+.1f}], McNemar p = {c['mcnemar_p']:.2f}")


if __name__ == "__main__":
    main()
