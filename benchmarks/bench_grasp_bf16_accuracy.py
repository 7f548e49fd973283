"""Accuracy change from bf16 autocast: the transfer Ours(360) detector in fp32 and in bf16 on >= 500 images.

The detector is the one notebook 03 trains on the whole rendered dataset and saves for ``graspsr detect``
(``results/<profile>/03_cornell_grasp_detection/ours360.pt``). Every image of the rendered dataset of the
profile's size, plus the real Cornell reference subset when present, goes through the label-free evaluation
crop (:func:`graspsr_lib.grasp.training.evaluation_samples`); the top-1 grasp
(:func:`~graspsr_lib.grasp.training.predict_top1`) is scored by the rectangle metric at Jaccard 25/30/35/40%
(:func:`~graspsr_lib.grasp.training.accuracy`), once in fp32 (contiguous memory) and once under bf16 autocast
with channels-last memory, the setting the notebook trains and evaluates in.

Reported per threshold and per image set (rendered, real, all): fp32 and bf16 accuracy, the change in
points (bf16 - fp32), the images whose correctness flipped either way; per set the fraction of images whose
top-1 grasp changed (a different grasp: centre moved more than 2 px, angle more than 5 degrees, or opening
or plate length more than 5%), and the centre shift. Target: bf16 loses at most 0.5 points at every
threshold over all images.

Most rendered images trained the model (all but the validation objects): the comparison is numerical (the
same model and inputs in two precisions), not a measure of generalisation.

Writes ``results/benchmarks/grasp_bf16_accuracy.json``.
Run: ``.venv/bin/python benchmarks/bench_grasp_bf16_accuracy.py [--profile default] [--checkpoint PATH]
[--rendered-dataset default] [--max-images N] [--threads 2] [--device cpu]``.
"""
from __future__ import annotations

import argparse
import copy
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from graspsr_lib import paths
from graspsr_lib.grasp.cornell import find_cornell_root, load_cornell
from graspsr_lib.grasp.crop import CroppedSample
from graspsr_lib.grasp.detect import TRAINING_NOTEBOOK, default_checkpoint, load_committed_detector
from graspsr_lib.grasp.detector import GraspDetector
from graspsr_lib.grasp.metric import THESIS_JACCARD_THRESHOLDS, rectangle_metric_at_thresholds
from graspsr_lib.grasp.rectangles import angle_difference
from graspsr_lib.grasp.training import LoadedImage, accuracy, evaluation_samples, load_images, predict_top1
from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.roofline import gemm_limit_gflops, limit_context
from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, build_rendered_dataset, is_built

NAME = "grasp_bf16_accuracy"
TARGET_LOSS_POINTS = 0.5
"""Largest accuracy loss from bf16 allowed at any threshold, percentage points."""
MIN_IMAGES = 500
"""Evaluation images the comparison needs."""
CHANGED_CENTRE_PX = 2.0
CHANGED_ANGLE_DEG = 5.0
CHANGED_SIZE_FRACTION = 0.05
"""A bf16 top-1 grasp differs from the fp32 one when its centre moved more than ``CHANGED_CENTRE_PX``, its
angle more than ``CHANGED_ANGLE_DEG`` (mod 180) or its ``w`` or ``h`` by more than ``CHANGED_SIZE_FRACTION``."""


class BenchmarkInputError(RuntimeError):
    """An input the benchmark needs is absent; the message says how to produce it."""


def evaluation_images(rendered_dataset: str, channels: str, max_images: int | None) -> dict[str, tuple[Path, list[LoadedImage]]]:
    """The image sets, ``name -> (root, images)``: ``rendered`` (required) and ``real`` (when present),
    each cut to its first ``max_images`` when given."""
    params = RenderedDatasetParams.named(rendered_dataset)
    if not is_built(params):
        raise BenchmarkInputError(
            f"the {rendered_dataset!r} rendered dataset is not in the cache: build it with `graspsr data build "
            f"--size {rendered_dataset}` (or run notebook {TRAINING_NOTEBOOK}, which builds it)")
    roots = {"rendered": build_rendered_dataset(params, progress=False)}
    reference = paths.reference_dir()
    real_root = find_cornell_root(reference) if reference is not None else None
    if real_root is not None:
        roots["real"] = real_root
    out = {}
    for name, root in roots.items():
        dataset = load_cornell(root)
        indices = range(len(dataset)) if max_images is None else range(min(max_images, len(dataset)))
        out[name] = (root, load_images(dataset, indices, depth=channels == "rgd", progress=False))
    return out


def top1_changed(fp32: np.ndarray, bf16: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whether each bf16 top-1 grasp ``(N, 5)`` is a different grasp from the fp32 one, and the centre shifts (px)."""
    shift = np.linalg.norm(bf16[:, :2] - fp32[:, :2], axis=1)
    angle = np.degrees(angle_difference(bf16[:, 2], fp32[:, 2]))
    size = np.abs(bf16[:, 3:5] / np.maximum(fp32[:, 3:5], 1e-9) - 1.0).max(axis=1)
    return (shift > CHANGED_CENTRE_PX) | (angle > CHANGED_ANGLE_DEG) | (size > CHANGED_SIZE_FRACTION), shift


def compare(fp32: np.ndarray, bf16: np.ndarray, samples: list[CroppedSample]) -> dict[str, Any]:
    """The comparison of one image set: accuracies, changes and flips per threshold, changed top-1 grasps."""
    acc_fp32, unscorable = accuracy(fp32, samples)
    acc_bf16, _ = accuracy(bf16, samples)
    scorable = [i for i, s in enumerate(samples) if s.scorable]
    positives = [samples[i].positives for i in scorable]
    correct_fp32 = rectangle_metric_at_thresholds(fp32[scorable], positives) if scorable else {}
    correct_bf16 = rectangle_metric_at_thresholds(bf16[scorable], positives) if scorable else {}
    changed, shift = top1_changed(fp32, bf16)
    thresholds = {}
    for t in THESIS_JACCARD_THRESHOLDS:
        a, b = correct_fp32.get(t, np.zeros(0, bool)), correct_bf16.get(t, np.zeros(0, bool))
        thresholds[f"{int(round(100 * t))}"] = {
            "fp32_accuracy": acc_fp32[t], "bf16_accuracy": acc_bf16[t],
            "change_points": acc_bf16[t] - acc_fp32[t],
            "images_lost": int((a & ~b).sum()), "images_gained": int((~a & b).sum()),
            "target_met": bool(acc_fp32[t] - acc_bf16[t] <= TARGET_LOSS_POINTS),
        }
    return {
        "n_images": len(samples), "unscorable": unscorable, "by_threshold": thresholds,
        "top1_changed_fraction": float(changed.mean()) if len(changed) else float("nan"),
        "top1_changed_images": int(changed.sum()),
        "centre_shift_px_median": float(np.median(shift)) if len(shift) else float("nan"),
        "centre_shift_px_max": float(shift.max()) if len(shift) else float("nan"),
    }


def run(model: GraspDetector, sets: dict[str, tuple[Path, list[LoadedImage]]], device: str) -> dict[str, Any]:
    """Top-1 grasps of every image in fp32 and in bf16 autocast (channels-last), compared per set and overall."""
    channels, size = model.config.channels, model.config.input_size[0]
    fp32_model = model.to(device).eval()
    bf16_model = copy.deepcopy(fp32_model).to(memory_format=torch.channels_last)
    per_set, grasps, all_samples, seconds = {}, {"fp32": [], "bf16": []}, [], {"fp32": 0.0, "bf16": 0.0}
    for name, (root, images) in sets.items():
        samples = evaluation_samples(images, size)
        tic = time.perf_counter()
        fp32 = predict_top1(fp32_model, samples, channels, bf16=False, channels_last=False)
        seconds["fp32"] += time.perf_counter() - tic
        tic = time.perf_counter()
        bf16 = predict_top1(bf16_model, samples, channels, bf16=True, channels_last=True)
        seconds["bf16"] += time.perf_counter() - tic
        per_set[name] = {"root": paths.display_path(root), **compare(fp32, bf16, samples)}
        grasps["fp32"].append(fp32)
        grasps["bf16"].append(bf16)
        all_samples += samples
    overall = compare(np.concatenate(grasps["fp32"]), np.concatenate(grasps["bf16"]), all_samples)
    return {"all": overall, "sets": per_set, "prediction_seconds": seconds}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="default", help="profile whose notebook-03 checkpoint is read")
    parser.add_argument("--checkpoint", type=Path, default=None,
                        help="detector checkpoint (default results/<profile>/03_cornell_grasp_detection/ours360.pt)")
    parser.add_argument("--rendered-dataset", choices=("smoke", "default", "paper"), default="default",
                        help="size of the rendered dataset the checkpoint was trained on")
    parser.add_argument("--max-images", type=int, default=None, help="at most this many images per set (quick check)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--device", default="cpu", help="cpu or cuda")
    args = parser.parse_args()
    if args.threads < 1 or (args.max_images is not None and args.max_images < 1):
        parser.error("--threads and --max-images must be at least 1")
    torch.set_num_threads(args.threads)
    checkpoint = args.checkpoint or default_checkpoint(args.profile)
    if not checkpoint.is_file():
        parser.error(f"no detector checkpoint at {checkpoint}: run `graspsr run {TRAINING_NOTEBOOK} --profile "
                     f"{args.profile}` first (it saves the transfer Ours(360) there), or pass --checkpoint")
    loaded = load_committed_detector(checkpoint)
    try:
        sets = evaluation_images(args.rendered_dataset, loaded.model.config.channels, args.max_images)
    except BenchmarkInputError as error:
        parser.error(str(error))
    load_before = os.getloadavg()
    result = run(loaded.model, sets, args.device)
    load_after = os.getloadavg()
    overall = result["all"]
    training_record = loaded.extra.get("record", {})
    n_real = result["sets"].get("real", {}).get("n_images", 0)
    record = {
        "weights_warnings": loaded.warnings,
        "description": __doc__.splitlines()[0],
        "checkpoint": paths.display_path(checkpoint),
        "detector": loaded.model.config.describe(),
        "rendered_dataset": args.rendered_dataset,
        "max_images_per_set": args.max_images,
        "device": args.device, "torch_threads": torch.get_num_threads(),
        "fp32_setting": "fp32, contiguous memory", "bf16_setting": "torch.autocast bfloat16, channels-last memory",
        "protocol": "label-free 360 evaluation crop (224: resized), top-1 grasp, rectangle metric (Jaccard > t, "
                    "angle < 30 deg), images without a positive in the crop not scored",
        "changed_top1_rule": f"centre moved > {CHANGED_CENTRE_PX} px, angle > {CHANGED_ANGLE_DEG} deg or w/h by "
                             f"> {CHANGED_SIZE_FRACTION:.0%}",
        "n_images": overall["n_images"], "min_images": MIN_IMAGES,
        "enough_images": overall["n_images"] >= MIN_IMAGES,
        "target": f"bf16 loses at most {TARGET_LOSS_POINTS} points at every threshold (all images)",
        "target_met": all(v["target_met"] for v in overall["by_threshold"].values()),
        "seen_in_training": (
            f"the model trained on {training_record.get('n_train', 'most')} rendered images and selected its "
            f"epoch on {training_record.get('n_val', 'the other')} (whole held-out objects); only the {n_real} "
            "real images are unseen. The comparison is numerical (one model, the same inputs, two precisions), "
            "not a measure of generalisation"),
        "training_record": training_record,
        **result,
        "load_average_before_after": [load_before, load_after],
        "roofline": {**limit_context("fp32", threads=args.threads),
                     "limit_bf16": gemm_limit_gflops("bf16", args.threads)},
    }
    out = write_benchmark(NAME, record)
    counts = ", ".join(f"{name}: {entry['n_images']}" for name, entry in result["sets"].items())
    print(f"{overall['n_images']} images ({counts}), "
          f"{overall['unscorable']} unscorable; top-1 changed on {overall['top1_changed_fraction']:.1%}")
    for t, v in overall["by_threshold"].items():
        print(f"  Jaccard {t}%: fp32 {v['fp32_accuracy']:.2f}  bf16 {v['bf16_accuracy']:.2f}  "
              f"change {v['change_points']:+.2f} points  (lost {v['images_lost']}, gained {v['images_gained']})")
    print(f"target (loss <= {TARGET_LOSS_POINTS} points): {'met' if record['target_met'] else 'NOT met'}; "
          f"{'enough' if record['enough_images'] else 'FEWER than'} {MIN_IMAGES} images")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
