"""What 07_sr_for_grasping's evaluation costs at a profile's network sizes: front ends and detectors, per frame.

Builds the front ends of ``07_sr_for_grasping`` (bicubic, EDSR, EDSR+, EDSR-PP, EMBSR, EMBSR+) with **untrained**
networks of 04's architecture in the profile (inference time does not depend on the weights) and the Darknet-19
detector at 03's width at 360, 180 and 90 px, and times each on one frame of the camera's size, in interleaved
rounds in one process (median over rounds). From those times and the profile's image counts it estimates the
wall time of 07's evaluation section (an estimate: the counts times the medians, not a run of the notebook).

Writes ``results/benchmarks/sr_grasp_budget_<profile>.json``.
Run: ``.venv/bin/python benchmarks/bench_sr_grasp_budget.py [--profile default] [--rounds 3] [--threads 2]
[--rendered-test 180 --real-test 49]``.
"""
from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import torch

from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.cpu import cpu_capabilities
from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.detector_setup import TRAINING_NOTEBOOK, DetectorSetup
from graspsr_lib.runner.profiles import notebook_parameters
from graspsr_lib.sr.training import TrainedModule, build_module_network
from graspsr_lib.sr_grasp import front_ends as fe
from graspsr_lib.sr_grasp import photo_sr
from graspsr_lib.sr_grasp.detectors import lowres_spec


def _untrained(config: Any) -> TrainedModule:
    model = build_module_network(config).eval()
    return TrainedModule(model, config, "untrained", "untrained", [], 0.0, 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="default")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rendered-test", type=int, default=180, help="rendered test images scored")
    parser.add_argument("--real-test", type=int, default=49, help="real reference images scored")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    settings = photo_sr.settings_from_parameters(notebook_parameters(photo_sr.SR_NOTEBOOK, args.profile))
    modules = {f"edsr_x{s}": _untrained(settings.train_config("edsr", scale=s)) for s in (2, 4)}
    modules.update({n: _untrained(settings.train_config("edsr_pp", scale=2)) for n in ("sr2to1", "sr4to2")})
    ends = {s: [fe.bicubic_front_end(s), *fe.sr_front_ends(modules, fe.PHOTOGRAPHS, s, settings)] for s in (2, 4)}
    setup = DetectorSetup.from_parameters(notebook_parameters(TRAINING_NOTEBOOK, args.profile))
    detectors = {360: setup.transfer_spec(ex.OURS_360).build(0).eval(),
                 **{360 // s: lowres_spec(setup, s).build(0).eval() for s in (2, 4)}}
    rng = np.random.default_rng(0)
    times: dict[str, list[float]] = {}
    for _ in range(args.rounds):
        for scale, chosen in ends.items():
            frame = rng.integers(0, 256, (360 // scale, 360 // scale, 3), dtype=np.uint8)
            for end in chosen:
                start = time.perf_counter()
                end.restore(frame)
                times.setdefault(f"{end.name} x{scale}", []).append(1000 * (time.perf_counter() - start))
        for side, model in detectors.items():
            x = torch.rand(1, 3, side, side)
            with torch.no_grad():
                start = time.perf_counter()
                model(x)
                times.setdefault(f"detector {side} px", []).append(1000 * (time.perf_counter() - start))
    median = {k: float(np.median(v)) for k, v in times.items()}
    # per image: every front end twice (photographs, rendered) under x2, x4 and low-cost (the x4 rows again), the
    # 360 detector after each, the low-resolution detector per camera; self-ensembled rows only on the subset
    repeat = {2: 1, 4: 2}
    shared: set[tuple[int, Any]] = set()  # EMBSR x2 shares EDSR-PP's function and is scored once
    plain = [(s, e) for s in ends for e in ends[s] if not e.self_ensemble
             and not ((s, e.upscale) in shared or shared.add((s, e.upscale)))]
    ensembled = [(s, e) for s in ends for e in ends[s] if e.self_ensemble]
    full = sum(repeat[s] * (1 if e.name == fe.BICUBIC else 2) * (median[f"{e.name} x{s}"] + median["detector 360 px"])
               for s, e in plain)
    full += median["detector 360 px"] + median["detector 180 px"] + 2 * median["detector 90 px"]
    ensemble = sum(repeat[s] * 2 * (median[f"{e.name} x{s}"] + median["detector 360 px"]) for s, e in ensembled)
    parameters = notebook_parameters("07_sr_for_grasping", args.profile)
    subset = parameters["ensemble_images"]
    images = min(parameters["max_test_images"] or args.rendered_test, args.rendered_test) + min(
        parameters["max_test_images"] or args.real_test, args.real_test)
    estimate_s = (images * full + 2 * subset * ensemble) / 1000
    record = {"profile": args.profile, "threads": args.threads, "rounds": args.rounds, "median_ms": median,
              "cpu": cpu_capabilities().as_record(), "images_scored": images, "ensemble_images_per_dataset": subset,
              "estimated_evaluation_s": estimate_s,
              "estimate": "images x (front ends + detector passes per image) + 2 datasets x subset x ensembled "
                          "front ends, from the medians above; not a run of the notebook"}
    print(write_benchmark(f"sr_grasp_budget_{args.profile}", record))
    print({k: round(v, 1) for k, v in median.items()}, f"estimated evaluation: {estimate_s / 60:.1f} min")


if __name__ == "__main__":
    main()
