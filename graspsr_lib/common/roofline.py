"""This CPU's own matrix-product limit, a network's FLOPs, and a timing as a fraction of that limit.

Speed figures from different machines do not compare by themselves (a 2-core AVX-512 guest without
native bf16 and an AMX server differ several times over). Each speed benchmark therefore also records

* the **limit**: :func:`gemm_limit_gflops`, the best of ``repeats`` (5) large square matrix products
  (2048 x 2048 by 2048 x 2048 by default) in the benchmark's precision and thread count, in GFLOP/s;
* the network's **FLOPs**: :func:`count_flops`, ``2 x`` the multiply-adds of its ``Conv2d``,
  ``ConvTranspose2d`` and ``Linear`` layers for one example input (see there for the convention);
* :func:`fraction_of_limit`: the network's FLOPs per second at the measured time, over the limit
  (1.0 = the network ran as fast as this CPU's best large GEMM; convolutions of small images or few
  channels usually stay well below that).

torch is imported inside the functions only, so importing this module stays cheap.
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, Iterator, Literal

from graspsr_lib.common.cpu import cpu_capabilities

if TYPE_CHECKING:  # pragma: no cover - typing only
    import torch

GemmPrecision = Literal["fp32", "bf16", "fp16", "int8"]

#: Precisions :func:`gemm_limit_gflops` can time (int8: ``torch._int_mm``, int8 x int8 -> int32).
GEMM_PRECISIONS: tuple[str, ...] = ("fp32", "bf16", "fp16", "int8")

#: The FLOP convention of :func:`count_flops`, for benchmark records.
FLOP_CONVENTION = ("FLOPs = 2 x multiply-adds of Conv2d, ConvTranspose2d and Linear layers (batch included); "
                   "biases, normalisation, activations, pooling, resampling and element-wise ops not counted")


@contextmanager
def _torch_threads(threads: int | None) -> Iterator[int]:
    """torch's intra-op thread count set to ``threads`` (``None``: left as is) and restored on exit."""
    import torch

    previous = torch.get_num_threads()
    if threads is not None:
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads={threads!r}; expected a positive integer or None (torch's current count)")
        torch.set_num_threads(threads)
    try:
        yield torch.get_num_threads()
    finally:
        torch.set_num_threads(previous)


def _gemm_operands(precision: str, size: int) -> tuple[Callable[[], Any], str]:
    """A zero-argument function running one ``size`` x ``size`` product in ``precision``, and its dtype name."""
    import torch

    generator = torch.Generator().manual_seed(0)
    if precision == "int8":
        if not hasattr(torch, "_int_mm"):
            raise ValueError("precision='int8' needs torch._int_mm, which this torch lacks")
        a = torch.randint(-128, 128, (size, size), dtype=torch.int8, generator=generator)
        b = torch.randint(-128, 128, (size, size), dtype=torch.int8, generator=generator)
        return (lambda: torch._int_mm(a, b)), "int8 x int8 -> int32"
    dtype = {"fp32": torch.float32, "bf16": torch.bfloat16, "fp16": torch.float16}[precision]
    a = torch.randn(size, size, generator=generator).to(dtype)
    b = torch.randn(size, size, generator=generator).to(dtype)
    out = torch.empty(size, size, dtype=dtype)
    return (lambda: torch.mm(a, b, out=out)), str(dtype).removeprefix("torch.")


def gemm_limit_gflops(precision: GemmPrecision = "fp32", threads: int | None = None, *, size: int = 2048,
                      repeats: int = 5, warmup: int = 1) -> dict[str, Any]:
    """This CPU's matrix-product limit: the best of ``repeats`` ``size``-square GEMMs, in GFLOP/s.

    One GEMM multiplies two ``size`` x ``size`` matrices (``2 * size**3`` FLOPs, a multiply-add counted as
    two) with torch (oneDNN / MKL) in ``precision`` (``"fp32"``, ``"bf16"``, ``"fp16"``; ``"int8"``:
    ``torch._int_mm``, int8 operands, int32 result, "FLOPs" then meaning integer operations) on ``threads``
    intra-op threads (``None``: torch's current count; the count is restored afterwards). ``warmup``
    untimed products come first. The limit is the fastest timed product: other load on a shared machine
    only ever slows a product down.

    Returns a JSON-able record: ``limit_gflops`` (best), ``median_gflops``, ``precision``, ``dtype``,
    ``threads``, ``shape`` (``[m, k, n]``), ``flops_per_gemm``, ``seconds`` (every timed product, s),
    ``best_s``, ``repeats``, ``warmup``, ``cpu_capabilities`` (:func:`graspsr_lib.common.cpu.cpu_capabilities`
    as a record) and ``what`` (a sentence). Emulated bf16 (a CPU without ``avx512_bf16`` / AMX) is timed
    as it is: its limit is then the emulation's, usually below fp32. Likewise ``"int8"`` times torch's own
    ``_int_mm`` CPU kernel, which on a CPU without VNNI is far below fp32 (0.7 GOP/s on one AVX-512 core
    here): a runtime with its own int8 kernels (ONNX Runtime, OpenVINO) may well beat that "limit".
    """
    if precision not in GEMM_PRECISIONS:
        raise ValueError(f"precision={precision!r}; expected one of {', '.join(GEMM_PRECISIONS)}")
    for name, value, least in (("size", size, 16), ("repeats", repeats, 1), ("warmup", warmup, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise ValueError(f"{name}={value!r}; expected an integer >= {least}")
    with _torch_threads(threads) as used:
        run, dtype = _gemm_operands(precision, size)
        for _ in range(warmup):
            run()
        seconds: list[float] = []
        for _ in range(repeats):
            start = time.perf_counter()
            run()
            seconds.append(time.perf_counter() - start)
    flops = 2 * size ** 3
    ordered = sorted(seconds)
    median_s = ordered[len(ordered) // 2] if len(ordered) % 2 else 0.5 * (ordered[len(ordered) // 2 - 1]
                                                                           + ordered[len(ordered) // 2])
    return {
        "what": f"best of {repeats} {size}x{size} by {size}x{size} matrix products (torch.mm) in {precision} "
                f"on {used} thread(s), GFLOP/s (a multiply-add = 2 FLOPs)",
        "limit_gflops": flops / ordered[0] / 1e9,
        "median_gflops": flops / median_s / 1e9,
        "precision": precision,
        "dtype": dtype,
        "threads": used,
        "shape": [size, size, size],
        "flops_per_gemm": flops,
        "seconds": seconds,
        "best_s": ordered[0],
        "repeats": repeats,
        "warmup": warmup,
        "cpu_capabilities": cpu_capabilities().as_record(),
    }


def _layer_macs(module: Any, inputs: tuple[Any, ...], output: Any) -> int:
    """Multiply-adds of one call of a ``Conv2d`` / ``ConvTranspose2d`` / ``Linear`` (batch included)."""
    import torch.nn as nn

    if isinstance(module, nn.ConvTranspose2d):
        # every input element is scattered to (out_channels / groups) x kh x kw output positions
        x = inputs[0]
        kh, kw = module.kernel_size
        return x.numel() * (module.out_channels // module.groups) * kh * kw
    if isinstance(module, nn.Conv2d):
        kh, kw = module.kernel_size
        return output.numel() * (module.in_channels // module.groups) * kh * kw
    if isinstance(module, nn.Linear):
        return output.numel() * module.in_features
    raise TypeError(f"{type(module).__name__}: no multiply-add rule")  # pragma: no cover - filtered by caller


def count_flops(model: "torch.nn.Module", example_input: "torch.Tensor | Sequence[torch.Tensor]") -> int:
    """FLOPs of one forward pass of ``model`` on ``example_input``: 2 x the multiply-adds of its layers.

    Convention (:data:`FLOP_CONVENTION`): the multiply-adds of every ``Conv2d``, ``ConvTranspose2d`` and
    ``Linear`` call, counted by forward hooks during one ``torch.no_grad`` forward pass, times 2; the
    batch is included (an input of batch ``N`` counts ``N`` times). Per call, with ``C_in``/``C_out``
    channels, ``g`` groups and a ``kh x kw`` kernel: ``Conv2d`` ``numel(output) * C_in/g * kh*kw``;
    ``ConvTranspose2d`` ``numel(input) * C_out/g * kh*kw``; ``Linear`` ``numel(output) * in_features``.
    Biases, batch norm, activations, pooling, pixel shuffles, interpolation and other element-wise work
    are not counted (they are a few percent at most for the networks here), nor layers called through
    ``torch.nn.functional`` directly. A layer called twice counts twice. Subclasses count as their base
    (so BN-folded or quantisation-wrapped convolutions that remain ``Conv2d`` count the same).

    ``example_input``: one tensor, or a sequence passed as positional arguments. The model's mode
    (train / eval) is left as is.
    """
    import torch
    import torch.nn as nn

    layer_types = (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)
    total = [0]

    def hook(module: nn.Module, inputs: tuple[Any, ...], output: Any) -> None:
        total[0] += _layer_macs(module, inputs, output)

    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, layer_types)]
    args = (example_input,) if isinstance(example_input, torch.Tensor) else tuple(example_input)
    try:
        with torch.no_grad():
            model(*args)
    finally:
        for handle in handles:
            handle.remove()
    return 2 * total[0]


def fraction_of_limit(flops: int | float, seconds: float, limit_gflops: float) -> float:
    """The rate ``flops / seconds`` as a fraction of ``limit_gflops`` (GFLOP/s): 1.0 = at the limit.

    ``flops``: the work of one timed run (e.g. :func:`count_flops` of a forward pass); ``seconds``: its
    time; ``limit_gflops``: :func:`gemm_limit_gflops`'s ``limit_gflops`` in the same precision and
    thread count.
    """
    for name, value in (("flops", flops), ("seconds", seconds), ("limit_gflops", limit_gflops)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise ValueError(f"{name}={value!r}; expected a positive finite number")
    return flops / seconds / 1e9 / limit_gflops


def timing_record(flops: int | float, seconds: float, limit: dict[str, Any]) -> dict[str, Any]:
    """One network timing with its roofline figures, for a benchmark record.

    ``limit``: a :func:`gemm_limit_gflops` record. Returns ``gflop`` (the network's FLOPs / 1e9),
    ``achieved_gflops`` (at ``seconds``) and ``fraction_of_limit``.
    """
    fraction = fraction_of_limit(flops, seconds, limit["limit_gflops"])
    return {"gflop": flops / 1e9, "achieved_gflops": flops / seconds / 1e9, "fraction_of_limit": fraction}


def limit_context(precision: GemmPrecision = "fp32", threads: int | None = None, **gemm: Any) -> dict[str, Any]:
    """The roofline fields every speed benchmark records: this CPU's capabilities and its GEMM limit.

    ``{"cpu_capabilities": ..., "limit": gemm_limit_gflops(precision, threads, **gemm),
    "flop_convention": FLOP_CONVENTION}``. For a benchmark without network FLOPs (geometry, resampling)
    the limit is context: how fast this machine is, so figures from different machines can be read
    side by side.
    """
    return {"cpu_capabilities": cpu_capabilities().as_record(),
            "limit": gemm_limit_gflops(precision, threads, **gemm),
            "flop_convention": FLOP_CONVENTION}
