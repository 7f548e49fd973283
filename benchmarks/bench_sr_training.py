"""Training speed of every SR module of notebooks 04/05 (default-profile sizes) against an earlier commit.

Writes ``results/benchmarks/sr_training.json``: for each module (EDSR-PP x2, EDSR x2/x4/x8, SRCNN, VDSR,
DnCNN, DnResNet at the default profile's widths, batch 8), training steps per second of this tree and of
the commit ``--before`` (default: the last commit before issue 14's speed work), timed by
:func:`graspsr_lib.common.speed.compare_commits`: interleaved rounds of fresh subprocesses, the same
statement against both versions' library, the same thread count. Each version trains with what its own
code does at the default profile: this tree in the channels-last format, precision by the CPU
(:func:`graspsr_lib.sr.experiments.training_bf16` of ``"auto"``) and EDSR x8 on 16 px LR patches; the
earlier commit in the contiguous format, fp32 and 32 px patches at x8. Both run on ``--threads`` threads
(default: all cores; the earlier default profile pinned SR training to 1 thread, so its real speed was
lower still: ``--threads 1`` measures that). Validation passes are switched off: steps only.
Random images stand in for the photographs (speed does not depend on pixel values).

Roofline (issue 16): the record holds this CPU's capabilities and the GEMM limit (best of 5 2048^2 GEMMs) in
this tree's training precision on ``--threads`` threads, and each module's ``fraction_of_limit`` after
(and before, against the fp32 limit): the training FLOPs of a timed run (3 forward passes' worth per step,
forward and the two backward products, of the batch of LR patches this tree trains on, counted by
:func:`graspsr_lib.common.roofline.count_flops`) per second over the limit.

Run: ``.venv/bin/python benchmarks/bench_sr_training.py [--before 867e038] [--rounds 6] [--steps 10]
[--name sr_training]`` (``--name``: another file stem, to keep the records of CPUs of both kinds).
"""
from __future__ import annotations

import argparse
import os

import torch

from graspsr_lib.common.benchmarks import write_benchmark
from graspsr_lib.common.cpu import cpu_capabilities, default_precision
from graspsr_lib.common.provenance import machine, package_versions
from graspsr_lib.common.roofline import FLOP_CONVENTION, count_flops, fraction_of_limit, gemm_limit_gflops
from graspsr_lib.common.speed import compare_commits
from graspsr_lib.sr.training import build_module_network

BEFORE = "867e038"
"""The last commit before the SR training speed work (channels-last, threads, x8 patch)."""

MODULES: dict[str, tuple[str, int]] = {
    "EDSR-PP x2 (EMBSR module)": ("edsr_pp", 2),
    "EDSR x2": ("edsr", 2),
    "EDSR x4": ("edsr", 4),
    "EDSR x8": ("edsr", 8),
    "SRCNN (x2 and x4 alike)": ("srcnn", 1),
    "VDSR (x2 and x4 alike)": ("vdsr", 1),
    "DnCNN": ("dncnn", 1),
    "DnResNet": ("dnresnet", 1),
}
"""Benchmark row -> (network, scale of the training config; SRCNN/VDSR/denoisers work at scale 1)."""

SETUP = """
import dataclasses, tempfile
from pathlib import Path
import numpy as np
from graspsr_lib.sr import experiments as ex
from graspsr_lib.sr.training import train_module
fields = {{f.name for f in dataclasses.fields(ex.SRSettings)}}
extra = {{"x8_patch": 16, "validation_images": 0}}
if "channels_last" in fields:
    extra["bf16"] = ex.training_bf16("auto")
settings = ex.SRSettings(sr_blocks=4, sr_width=24, sr_res_scale=1.0, bicubic_residual=True, dn_blocks=4, dn_width=32,
                         dncnn_depth=8, dncnn_width=32, vdsr_depth=6, vdsr_width=24, srcnn_channels=(64, 32),
                         batch_size=8, patch=32, iterations={steps}, lr=1e-3, lr_step_fraction=2 / 3,
                         **{{k: v for k, v in extra.items() if k in fields}})
network, scale = {network!r}, {scale}
if network == "edsr":
    config = settings.train_config("edsr", scale=scale, iterations={steps})
    if scale == 8 and "x8_patch" in fields:
        config = dataclasses.replace(config, patch=settings.x8_patch)
else:
    config = settings.train_config(network, scale=scale if network == "edsr_pp" else 1)
config = dataclasses.replace(config, checkpoint_every=10**6)
rng = np.random.default_rng(0)
side = max(96, 2 * config.patch)
pairs = []
for _ in range(2):
    lr = rng.integers(0, 256, (side, side, 3), dtype=np.uint8)
    pairs.append((lr, lr.repeat(config.scale, axis=0).repeat(config.scale, axis=1)))
"""

STATEMENT = "train_module(config, pairs, workdir=Path(tempfile.mkdtemp()), progress=False)"
TRAINING_PASSES = 3
"""FLOPs of one training step, in forward passes: the forward and the backward's input and weight products."""


def training_flops_per_step(setup: str) -> tuple[int, dict[str, int]]:
    """Training FLOPs of one step of the module ``setup`` builds in this tree (:data:`TRAINING_PASSES` x the
    forward FLOPs of a batch of LR patches ``(batch, 3, patch, patch)``), and the batch and patch used."""
    namespace: dict = {}
    exec(setup, namespace)  # the benchmark's own setup code, for this tree: builds ``config``
    config = namespace["config"]
    network = build_module_network(config).eval()
    example = torch.zeros(config.batch_size, 3, config.patch, config.patch)
    return TRAINING_PASSES * count_flops(network, example), {"batch": config.batch_size, "lr_patch": config.patch}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", default=BEFORE, help="the earlier commit (default: %(default)s)")
    parser.add_argument("--rounds", type=int, default=6, help="interleaved rounds (6 or more give a verdict)")
    parser.add_argument("--steps", type=int, default=10, help="training steps per timed run")
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--timeout", type=float, default=600.0,
                        help="seconds one timed subprocess may run (raise it on a loaded machine)")
    parser.add_argument("--name", default="sr_training",
                        help="file stem under results/benchmarks/ (default: %(default)s; name another CPU's "
                             "record, e.g. sr_training_native_bf16, to keep both)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    precision = default_precision()
    limits = {"fp32": gemm_limit_gflops("fp32", args.threads)}
    if precision != "fp32":
        limits[precision] = gemm_limit_gflops(precision, args.threads)
    rows = {}
    for label, (network, scale) in MODULES.items():
        setup = SETUP.format(steps=args.steps, network=network, scale=scale)
        flops_per_step, shape = training_flops_per_step(setup)
        result = compare_commits(args.before, STATEMENT, setup=setup, rounds=args.rounds, threads=args.threads,
                                 repeats=2, warmup=0, timeout_s=args.timeout)
        summary = result["summary"]
        before_s, after_s = summary["before"]["median_s"], summary["after"]["median_s"]
        rows[label] = {
            "network": network,
            "steps_per_s_before": args.steps / before_s,
            "steps_per_s_after": args.steps / after_s,
            "speedup_of_medians": summary["speedup_of_medians"],
            "verdict": summary["verdict"],
            "training_gflop_per_step_after": flops_per_step / 1e9, "batch_after": shape,
            "fraction_of_limit_after": fraction_of_limit(flops_per_step * args.steps, after_s,
                                                         limits[precision]["limit_gflops"]),
            "fraction_of_limit_before_note": "not given: the earlier commit trains EDSR x8 on other patches and "
                                             "its own precision, so this tree's FLOPs do not describe its run",
            "comparison": result,
        }
        print(f"{label:>28}: {args.steps / before_s:6.2f} -> {args.steps / after_s:6.2f} steps/s "
              f"({summary['speedup_of_medians']:.2f}x, {summary['verdict']})", flush=True)
    record = {
        "what": "SR module training steps per second at the default profile's sizes (batch 8, LR patch 32; "
                "EDSR x8 16 px after, 32 px before), this tree against an earlier commit, interleaved",
        "steps_per_run": args.steps,
        "threads": args.threads,
        "precision_after": default_precision(),
        "modules": rows,
        "cpu": cpu_capabilities().as_record(),
        "roofline": {"cpu_capabilities": cpu_capabilities().as_record(), "limits": limits,
                     "limit_precision_after": precision, "flop_convention": FLOP_CONVENTION,
                     "training_passes_per_step": TRAINING_PASSES},
        "machine": machine(),
        "packages": {k: v for k, v in package_versions().items() if k in ("torch", "numpy")},
    }
    print(f"wrote {write_benchmark(args.name, record)}")


if __name__ == "__main__":
    main()
