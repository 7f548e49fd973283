"""The roofline helpers: exact FLOP counts of small known layers, the GEMM limit record, the fraction."""
from __future__ import annotations

import json
import math

import pytest
import torch
import torch.nn as nn

from graspsr_lib.common.roofline import (
    FLOP_CONVENTION,
    count_flops,
    fraction_of_limit,
    gemm_limit_gflops,
    timing_record,
)


def test_conv2d_flops_by_hand() -> None:
    # 3 -> 8 channels, 3x3, stride 1, padding 1 on 2 x 3 x 10 x 12: output 2 x 8 x 10 x 12,
    # each output element is 3 * 3 * 3 = 27 multiply-adds.
    conv = nn.Conv2d(3, 8, 3, padding=1)
    assert count_flops(conv, torch.zeros(2, 3, 10, 12)) == 2 * (2 * 8 * 10 * 12) * 27


def test_strided_grouped_conv_flops() -> None:
    # 8 -> 4 channels in 2 groups (4 input channels per group), 5x3 kernel, stride 2, no padding, 1 x 8 x 11 x 9:
    # output height (11 - 5) // 2 + 1 = 4, width (9 - 3) // 2 + 1 = 4.
    conv = nn.Conv2d(8, 4, (5, 3), stride=2, groups=2, bias=False)
    assert count_flops(conv, torch.zeros(1, 8, 11, 9)) == 2 * (4 * 4 * 4) * (4 * 5 * 3)


def test_depthwise_conv_flops() -> None:
    conv = nn.Conv2d(6, 6, 3, padding=1, groups=6)
    assert count_flops(conv, torch.zeros(1, 6, 7, 7)) == 2 * (6 * 7 * 7) * 9


def test_conv_transpose_flops() -> None:
    # each of the 1 x 4 x 5 x 6 input elements meets 3 output channels x 2 x 2 kernel taps
    deconv = nn.ConvTranspose2d(4, 3, 2, stride=2)
    assert count_flops(deconv, torch.zeros(1, 4, 5, 6)) == 2 * (4 * 5 * 6) * 3 * 2 * 2


def test_linear_flops_with_extra_dims() -> None:
    assert count_flops(nn.Linear(7, 5), torch.zeros(3, 4, 7)) == 2 * (3 * 4 * 5) * 7


def test_model_sums_layers_ignores_others_and_counts_repeats() -> None:
    class Net(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.conv = nn.Conv2d(1, 2, 3)  # 1 x 1 x 6 x 6 -> 1 x 2 x 4 x 4: 32 x 9 MACs
            self.bn = nn.BatchNorm2d(2)
            self.fc = nn.Linear(32, 10)  # 320 MACs per call
            self.relu = nn.ReLU()

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            y = self.relu(self.bn(self.conv(x))).flatten(1)
            return self.fc(y) + self.fc(y)  # the same layer called twice counts twice

    net = Net()
    before = [m.training for m in net.modules()]
    assert count_flops(net, torch.zeros(1, 1, 6, 6)) == 2 * (32 * 9 + 2 * 320)
    assert [m.training for m in net.modules()] == before  # mode left as is
    assert not net.conv._forward_hooks  # hooks removed
    # a second call counts afresh
    assert count_flops(net, (torch.zeros(2, 1, 6, 6),)) == 2 * 2 * (32 * 9 + 2 * 320)


def test_gemm_limit_record_fields() -> None:
    record = gemm_limit_gflops("fp32", threads=1, size=256, repeats=3)
    assert record["precision"] == "fp32" and record["dtype"] == "float32"
    assert record["threads"] == 1 and record["shape"] == [256, 256, 256]
    assert record["flops_per_gemm"] == 2 * 256 ** 3
    assert len(record["seconds"]) == 3 and record["repeats"] == 3
    assert record["best_s"] == min(record["seconds"])
    assert math.isclose(record["limit_gflops"], 2 * 256 ** 3 / min(record["seconds"]) / 1e9)
    assert record["limit_gflops"] >= record["median_gflops"] > 0
    caps = record["cpu_capabilities"]
    assert {"avx2", "avx512f", "native_bf16", "default_precision"} <= set(caps)
    json.dumps(record)  # JSON-able


def test_gemm_limit_restores_threads_and_checks_arguments() -> None:
    before = torch.get_num_threads()
    gemm_limit_gflops("bf16", threads=1, size=64, repeats=1)
    assert torch.get_num_threads() == before
    with pytest.raises(ValueError, match="precision"):
        gemm_limit_gflops("fp64")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="threads"):
        gemm_limit_gflops("fp32", threads=0, size=64)
    with pytest.raises(ValueError, match="repeats"):
        gemm_limit_gflops("fp32", size=64, repeats=0)


def test_fraction_of_limit_and_timing_record() -> None:
    # 10 GFLOP in 0.5 s = 20 GFLOP/s, a quarter of an 80 GFLOP/s limit
    assert fraction_of_limit(10e9, 0.5, 80.0) == pytest.approx(0.25)
    record = timing_record(10e9, 0.5, {"limit_gflops": 80.0})
    assert record == pytest.approx({"gflop": 10.0, "achieved_gflops": 20.0, "fraction_of_limit": 0.25})
    for bad in ((0, 1.0, 1.0), (1.0, 0.0, 1.0), (1.0, 1.0, float("nan")), (1.0, -1.0, 1.0)):
        with pytest.raises(ValueError):
            fraction_of_limit(*bad)
    assert "2 x multiply-adds" in FLOP_CONVENTION


def test_limit_context_fields() -> None:
    from graspsr_lib.common.roofline import limit_context

    context = limit_context("fp32", threads=1, size=128, repeats=2)
    assert set(context) == {"cpu_capabilities", "limit", "flop_convention"}
    assert context["limit"]["threads"] == 1 and context["limit"]["shape"] == [128, 128, 128]
    assert context["cpu_capabilities"] == context["limit"]["cpu_capabilities"]
