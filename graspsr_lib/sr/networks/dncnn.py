"""DnCNN (Zhang et al. 2017): residual-learning denoiser, the baseline of DnResNet (thesis Section 3.1).

conv-ReLU, ``depth - 2`` x conv-BN-ReLU, conv; the network predicts the noise (residual) and the output
is ``x - net(x)``. Used at the x4 LR resolution of NTIRE 2018 Tracks 2/3: input ``(N, 3, H, W)`` RGB in
[0, 1] -> output ``(N, 3, H, W)``. Convolutions followed by BN carry no bias.
"""
from __future__ import annotations

from torch import Tensor, nn

from graspsr_lib.sr.networks.common import check_image_batch, check_positive_int, conv, zero_conv_


class DnCNN(nn.Module):
    """``out = x - tail(body(x))``."""

    def __init__(self, depth: int, width: int) -> None:
        super().__init__()
        if check_positive_int("depth", depth) < 3:
            raise ValueError(f"depth must be >= 3 (first, middle and last conv), got {depth}")
        check_positive_int("width", width)
        layers: list[nn.Module] = [conv(3, width), nn.ReLU(inplace=True)]
        for _ in range(depth - 2):
            layers += [conv(width, width, bias=False), nn.BatchNorm2d(width), nn.ReLU(inplace=True)]
        self.body = nn.Sequential(*layers)
        self.tail = conv(width, 3)

    def forward(self, x: Tensor) -> Tensor:
        """``(N, 3, H, W)`` degraded RGB in [0, 1] -> restored ``(N, 3, H, W)``."""
        check_image_batch(x, "DnCNN")
        return x - self.tail(self.body(x))


def dncnn(*, depth: int = 17, width: int = 64, identity_start: bool = False) -> DnCNN:
    """DnCNN with 17 layers of 64 channels by default. ``identity_start``: the last conv starts at zero, so
    the untrained network returns its input (a diagnostic start: training moves away from doing nothing)."""
    network = DnCNN(depth, width)
    if identity_start:
        zero_conv_(network.tail)
    return network
