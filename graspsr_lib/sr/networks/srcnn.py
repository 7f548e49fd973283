"""SRCNN (Dong et al. 2014), the first CNN for SR (thesis Section 3.1).

The LR image is first upscaled to the target size by bicubic interpolation (the caller's job, with the
MATLAB-compatible resize of the protocols); SRCNN restores detail at that size. Layers 9-1-5 with 64 and
32 channels: conv-ReLU-conv-ReLU-conv. Unlike the original (valid convolutions, smaller output), zero
padding keeps the size: input ``(N, 3, H, W)`` RGB in [0, 1] -> output ``(N, 3, H, W)``.

``bicubic_residual`` (off in the published network; for CPU profiles) adds the bicubic input back,
``out = x + tail(body(x))`` with the tail initialised at N(0, 0.001), so short training starts from bicubic quality.
"""
from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor, nn

from graspsr_lib.sr.networks.common import check_image_batch, check_positive_int, conv


SRCNN_TAIL_INIT_STD = 1e-3
"""Standard deviation of the reconstruction layer's initial weights with ``bicubic_residual`` (Dong et al.)."""


class SRCNN(nn.Module):
    """Patch extraction, non-linear mapping and reconstruction convolutions on a bicubic-upscaled image."""

    def __init__(self, channels: Sequence[int], kernels: Sequence[int], bicubic_residual: bool = False) -> None:
        super().__init__()
        if len(channels) != 2 or len(kernels) != 3:
            raise ValueError(
                f"SRCNN needs 2 hidden channel counts and 3 kernel sizes, got channels={tuple(channels)} "
                f"and kernels={tuple(kernels)}"
            )
        c1, c2 = (check_positive_int("channels entry", c) for c in channels)
        k1, k2, k3 = (check_positive_int("kernels entry", k) for k in kernels)
        self.body = nn.Sequential(conv(3, c1, k1), nn.ReLU(inplace=True), conv(c1, c2, k2), nn.ReLU(inplace=True))
        self.tail = conv(c2, 3, k3)
        self.bicubic_residual = bicubic_residual
        if bicubic_residual:
            # SRCNN's own initialisation of its reconstruction layer, N(0, 0.001): the output starts within
            # a fraction of a grey level of the bicubic input, yet the body receives gradients from the
            # first step. A zero tail (as in EDSR's residual here) lets Adam's normalised steps drive the
            # ReLUs of the body dead before the tail grows, and the network stays at bicubic (measured:
            # 300 steps at lr 1e-3 ended with 90% dead units and output == bicubic to 8 bit).
            nn.init.normal_(self.tail.weight, std=SRCNN_TAIL_INIT_STD)
            nn.init.zeros_(self.tail.bias)

    def forward(self, x: Tensor) -> Tensor:
        """``(N, 3, H, W)`` bicubic-upscaled RGB in [0, 1] -> ``(N, 3, H, W)``."""
        check_image_batch(x, "SRCNN")
        out = self.tail(self.body(x))
        return x + out if self.bicubic_residual else out


def srcnn(*, channels: Sequence[int] = (64, 32), kernels: Sequence[int] = (9, 1, 5),
          bicubic_residual: bool = False) -> SRCNN:
    """SRCNN 9-1-5 with 64/32 channels by default."""
    return SRCNN(channels, kernels, bicubic_residual)
