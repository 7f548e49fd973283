"""Inference speed of the Chapter III SR modules on this CPU: ms per output megapixel.

Cases (random weights: speed does not depend on them; whole-image forward passes, no tiling, under
``torch.inference_mode``):

* EDSR x2 and EDSR-PP x2 ("thesis" pyramid) modules, and the EMBSR x8 chain (three EDSR-PP x2 modules,
  8-bit rounding between them as in :func:`graspsr_lib.sr.embsr.run_chain`);
* at the default profile's width (4 blocks x 24 channels, bicubic residual) on a 128 x 128 LR input
  (chain: 32 x 32), and at the thesis's full width (32 blocks x 256 channels, residual scaling 0.1)
  on a small crop (24 x 24 LR; chain: 6 x 6);
* each in float32, bfloat16 autocast, channels-last float32 and channels-last with bfloat16;
* plus the cost of the 8-variant geometric self-ensemble (float32) for every network and width.

Each timing is the median of ``--repeats`` runs after one warm-up. Roofline (issue 16): the record holds
the CPU capabilities and this CPU's limit (best of 5 2048^2 GEMMs in fp32 and bf16 on ``--threads``
threads), and each row its network FLOPs (:func:`graspsr_lib.common.roofline.count_flops`, x8 with
self-ensemble) and ``fraction_of_limit`` at the measured time (bf16 variants against the bf16 limit).
Writes ``results/benchmarks/sr_speed.json``.
Usage: ``python benchmarks/bench_sr_speed.py [--threads 2] [--repeats 3]`` (a few minutes on 2 cores).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from datetime import datetime, timezone
from typing import Any

import torch
from torch import Tensor, nn

from graspsr_lib import paths
from graspsr_lib.common import provenance
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.common.cpu import cpu_capabilities
from graspsr_lib.common.roofline import FLOP_CONVENTION, count_flops, fraction_of_limit, gemm_limit_gflops
from graspsr_lib.sr.ensemble import self_ensemble
from graspsr_lib.sr.networks import count_parameters, edsr, edsr_pp

OUTPUT = paths.RESULTS_DIR / "benchmarks" / "sr_speed.json"
WIDTHS: dict[str, dict[str, Any]] = {
    "default": {"n_resblocks": 4, "n_feats": 24, "res_scale": 1.0, "bicubic_residual": True},
    "full": {"n_resblocks": 32, "n_feats": 256, "res_scale": 0.1, "bicubic_residual": False},
}
LR_SIDE = {("default", "module"): 128, ("default", "chain"): 32, ("full", "module"): 24, ("full", "chain"): 6}
VARIANTS: dict[str, tuple[bool, bool]] = {
    "fp32": (False, False), "bf16_autocast": (True, False),
    "channels_last_fp32": (False, True), "channels_last_bf16": (True, True),
}
"""Variant -> (bfloat16 autocast, channels-last memory format)."""


def build(kind: str, width: str) -> list[nn.Module]:
    """The modules of one case: one x2 network, or the three EDSR-PP modules of the x8 chain."""
    torch.manual_seed(0)
    kwargs = WIDTHS[width]
    if kind == "edsr_x2":
        return [edsr(2, **kwargs).eval()]
    if kind == "edsr_pp_x2":
        return [edsr_pp(2, **kwargs).eval()]
    return [edsr_pp(2, **kwargs).eval() for _ in range(3)]


def chain_forward(modules: list[nn.Module], x: Tensor, *, bf16: bool, channels_last: bool, ensemble: bool) -> Tensor:
    """Run ``modules`` in order on ``x (1, 3, h, w)``, rounding to 8-bit levels between them."""
    for module in modules:
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            out = self_ensemble(module, x) if ensemble else module(x)
        x = torch.floor(out.float().clamp(0, 1) * 255 + 0.5) / 255
    return x


def timed(fn: Callable[[], Tensor], repeats: int) -> float:
    """Median seconds of ``fn()`` over ``repeats`` runs after one warm-up."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def chain_flops(modules: list[nn.Module], side: int) -> int:
    """FLOPs of one pass of ``modules`` (each x2) from a ``side`` x ``side`` RGB input, 8-bit rounding not counted."""
    total = 0
    for module in modules:
        total += count_flops(module, torch.rand(1, 3, side, side))
        side *= 2
    return total


def measure(kind: str, width: str, repeats: int, limits: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    modules = build(kind, width)
    side = LR_SIDE[(width, "chain" if kind == "embsr_x8_chain" else "module")]
    scale = 8 if kind == "embsr_x8_chain" else 2
    x = torch.rand(1, 3, side, side, generator=torch.Generator().manual_seed(0))
    output_mpx = (scale * side) ** 2 / 1e6
    flops = chain_flops(modules, side)
    rows = []
    variants = [(name, flags, False) for name, flags in VARIANTS.items()] + [("fp32_self_ensemble", (False, False), True)]
    for name, (bf16, channels_last), ensemble in variants:
        for module in modules:
            module.to(memory_format=torch.channels_last if channels_last else torch.contiguous_format)
        with torch.inference_mode():
            seconds = timed(lambda: chain_forward(modules, x, bf16=bf16, channels_last=channels_last,
                                                  ensemble=ensemble), repeats)
        rows.append({"case": kind, "width": width, "variant": name, "lr_input_px": [side, side],
                     "output_px": [scale * side, scale * side], "parameters": sum(count_parameters(m) for m in modules),
                     "seconds": round(seconds, 4), "ms_per_output_megapixel": round(1000 * seconds / output_mpx, 1)})
        row_flops = flops * (8 if ensemble else 1)
        precision = "bf16" if bf16 else "fp32"
        rows[-1].update({"gflop": row_flops / 1e9, "roofline_precision": precision,
                         "fraction_of_limit": fraction_of_limit(row_flops, seconds, limits[precision]["limit_gflops"])})
        print(json.dumps(rows[-1]), flush=True)
    fp32 = rows[0]["seconds"]
    for row in rows[1:]:
        row["relative_to_fp32"] = round(row["seconds"] / fp32, 3)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    limits = {precision: gemm_limit_gflops(precision, args.threads) for precision in ("fp32", "bf16")}
    load_before = os.getloadavg()[0]
    started = time.perf_counter()
    cases = [row for width in WIDTHS for kind in ("edsr_x2", "edsr_pp_x2", "embsr_x8_chain")
             for row in measure(kind, width, args.repeats if width == "default" else max(1, args.repeats - 1),
                                limits)]
    report = {
        "benchmark": "sr_speed",
        "description": "whole-image inference of random-weight SR modules on this CPU: ms per output megapixel",
        "widths": WIDTHS,
        "lr_input_side_px": {f"{w}/{k}": v for (w, k), v in LR_SIDE.items()},
        "threads": torch.get_num_threads(),
        "repeats": {"default": args.repeats, "full": max(1, args.repeats - 1)},
        "cases": cases,
        "roofline": {"limits": limits, "flop_convention": FLOP_CONVENTION,
                     "note": "fraction_of_limit = row FLOPs / median seconds / limit of the row's precision"},
        "cpu_capabilities": cpu_capabilities().as_record(),
        "wall_s": round(time.perf_counter() - started, 1),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
        "cpu_bf16": {"mkldnn_bf16_supported": torch.backends.mkldnn.is_available()
                     and torch.ops.mkldnn._is_mkldnn_bf16_supported()},
        "machine": provenance.machine(),
        "packages": provenance.package_versions(("torch", "numpy")),
        "git": provenance.git_state(),
    }
    atomic_write_text(OUTPUT, json.dumps(report, indent=2) + "\n")
    print(f"wrote {paths.display_path(OUTPUT)}")


if __name__ == "__main__":
    main()
