"""DnResNet: denoising/deblurring module of EMBSR (thesis Section 3.2.3, Figs. 3.3 and 3.4).

DnCNN with its conv-BN-ReLU layers replaced by residual blocks conv-BN-ReLU-conv-BN with residual
scaling, as built by the authors' public code: MeanShift(-DIV2K mean) -> head conv ``head_kernel``
(7x7, 3 -> F) -> ReLU -> ``n_resblocks`` residual blocks -> tail conv 3x3 (F -> 3) -> global skip from the
input. The mean shifts cancel on the skip, so ``out = x + tail(body(head(x - mean)))``. No trunk conv
follows the blocks (the authors' DnResNet has none). Input ``(N, 3, H, W)`` RGB in [0, 1] at the x4 LR
resolution -> output ``(N, 3, H, W)``.
"""
from __future__ import annotations

from torch import Tensor, nn

from graspsr_lib.sr.networks.common import (
    MeanShift,
    ResBlock,
    check_image_batch,
    check_positive_int,
    conv,
    zero_conv_,
)


class DnResNet(nn.Module):
    """``out = x + tail(body(head(sub_mean(x))))``."""

    def __init__(self, n_resblocks: int, n_feats: int, res_scale: float, head_kernel: int) -> None:
        super().__init__()
        check_positive_int("n_resblocks", n_resblocks)
        check_positive_int("n_feats", n_feats)
        check_positive_int("head_kernel", head_kernel)
        self.sub_mean = MeanShift(-1)
        self.head = nn.Sequential(conv(3, n_feats, head_kernel), nn.ReLU(inplace=True))
        self.body = nn.Sequential(
            *(ResBlock(n_feats, res_scale=res_scale, batch_norm=True) for _ in range(n_resblocks))
        )
        self.tail = conv(n_feats, 3)

    def forward(self, x: Tensor) -> Tensor:
        """``(N, 3, H, W)`` degraded RGB in [0, 1] -> restored ``(N, 3, H, W)``."""
        check_image_batch(x, "DnResNet")
        return x + self.tail(self.body(self.head(self.sub_mean(x))))


def dnresnet(
    *, n_resblocks: int = 16, n_feats: int = 128, res_scale: float = 0.1, head_kernel: int = 7,
    identity_start: bool = False,
) -> DnResNet:
    """DnResNet as in the authors' code by default: 7x7 head, 16 blocks x 128 channels, scaling 0.1.
    ``identity_start``: the tail conv starts at zero, so the untrained network returns its input."""
    network = DnResNet(n_resblocks, n_feats, res_scale, head_kernel)
    if identity_start:
        zero_conv_(network.tail)
    return network
