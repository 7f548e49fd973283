"""Building blocks shared by the Chapter III networks (thesis Sections 3.1-3.2).

Image convention for every network of this package: float tensors ``(N, 3, H, W)``, RGB, values in
[0, 1] (``rgb_range = 1``, as in the EDSR family). Convolutions use zero "same" padding, so spatial
sizes change only in upsamplers.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

DIV2K_RGB_MEAN: tuple[float, float, float] = (0.4488, 0.4371, 0.4040)
"""Mean RGB of the DIV2K training images in [0, 1], as used by EDSR's MeanShift."""


def check_positive_int(name: str, value: object) -> int:
    """Return ``value`` if it is an ``int`` >= 1, else raise ``ValueError`` naming the parameter."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return value


def check_image_batch(x: Tensor, network: str, channels: int = 3) -> None:
    """Raise ``ValueError`` unless ``x`` is a floating tensor ``(N, channels, H, W)``."""
    if x.ndim != 4 or x.shape[1] != channels or not x.is_floating_point():
        raise ValueError(
            f"{network} expects a float tensor (N, {channels}, H, W) with RGB values in [0, 1], "
            f"got dtype {x.dtype} and shape {tuple(x.shape)}"
        )


def count_parameters(model: nn.Module) -> int:
    """Number of trainable scalars (``requires_grad``) of ``model``; buffers are not counted."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def conv(in_channels: int, out_channels: int, kernel_size: int = 3, *, bias: bool = True) -> nn.Conv2d:
    """``kernel_size`` x ``kernel_size`` convolution, stride 1, zero padding that keeps H and W (odd kernels)."""
    if kernel_size % 2 == 0:
        raise ValueError(f"kernel_size must be odd to keep the spatial size, got {kernel_size}")
    return nn.Conv2d(in_channels, out_channels, kernel_size, padding=kernel_size // 2, bias=bias)


def zero_conv_(layer: nn.Conv2d) -> nn.Conv2d:
    """Set ``layer``'s weight (and bias) to zero in place: a residual branch ending in it starts as nothing,
    so a network ``x + branch(x)`` starts as the identity. Returns ``layer``."""
    nn.init.zeros_(layer.weight)
    if layer.bias is not None:
        nn.init.zeros_(layer.bias)
    return layer


def bicubic_upsample(x: Tensor, scale: int) -> Tensor:
    """``(N, C, H, W) -> (N, C, scale H, scale W)`` with torch's bicubic (a = -0.75, align_corners=False).

    Used only as a learned network's global skip; it is not MATLAB's ``imresize`` (a = -0.5), which the
    evaluation protocols require for making inputs.
    """
    return F.interpolate(x, scale_factor=scale, mode="bicubic", align_corners=False)


class MeanShift(nn.Module):
    """Add ``sign * rgb_range * mean`` per channel: ``(N, 3, H, W) -> (N, 3, H, W)``.

    ``sign = -1`` subtracts the DIV2K mean at a network's input, ``sign = +1`` adds it back at the output.
    The shift is a buffer: it is saved with the state dict but never trained.
    """

    shift: Tensor

    def __init__(
        self,
        sign: Literal[-1, 1],
        mean: Sequence[float] = DIV2K_RGB_MEAN,
        rgb_range: float = 1.0,
    ) -> None:
        super().__init__()
        if sign not in (-1, 1):
            raise ValueError(f"sign must be -1 or +1, got {sign!r}")
        if len(mean) != 3:
            raise ValueError(f"mean must have 3 (RGB) values, got {len(mean)}")
        shift = sign * rgb_range * torch.tensor([float(m) for m in mean])
        self.register_buffer("shift", shift.view(1, 3, 1, 1))

    def forward(self, x: Tensor) -> Tensor:
        return x + self.shift.to(x.dtype)


class ResBlock(nn.Module):
    """Residual block ``x + res_scale * body(x)``: ``(N, C, H, W) -> (N, C, H, W)``.

    ``batch_norm=False``: body = conv-ReLU-conv (EDSR, thesis Fig. 3.4 middle).
    ``batch_norm=True``: body = conv-BN-ReLU-conv-BN (SRResNet's block with EDSR's residual scaling;
    the DnResNet block of thesis Fig. 3.4 right). Convolutions followed by BN carry no bias.
    """

    def __init__(
        self, n_feats: int, *, kernel_size: int = 3, res_scale: float = 1.0, batch_norm: bool = False
    ) -> None:
        super().__init__()
        check_positive_int("n_feats", n_feats)
        layers: list[nn.Module] = [conv(n_feats, n_feats, kernel_size, bias=not batch_norm)]
        if batch_norm:
            layers.append(nn.BatchNorm2d(n_feats))
        layers += [nn.ReLU(inplace=True), conv(n_feats, n_feats, kernel_size, bias=not batch_norm)]
        if batch_norm:
            layers.append(nn.BatchNorm2d(n_feats))
        self.body = nn.Sequential(*layers)
        self.res_scale = float(res_scale)

    def forward(self, x: Tensor) -> Tensor:
        return x + self.res_scale * self.body(x)


def upsampling_factors(scale: int) -> tuple[int, ...]:
    """Pixel-shuffle stages for ``scale``: powers of two as repeated x2 (x8 = 2, 2, 2), x3 as one stage."""
    check_positive_int("scale", scale)
    if scale == 3:
        return (3,)
    if scale >= 2 and scale & (scale - 1) == 0:
        return (2,) * int(math.log2(scale))
    raise ValueError(f"scale must be 3 or a power of two >= 2 (2, 4, 8, ...), got {scale}")


class Upsampler(nn.Sequential):
    """EDSR's sub-pixel upsampler: per stage f, conv 3x3 C -> f^2 C then pixel shuffle f.

    ``(N, C, H, W) -> (N, C, scale H, scale W)``; stages from :func:`upsampling_factors`.
    """

    def __init__(self, scale: int, n_feats: int) -> None:
        layers: list[nn.Module] = []
        for factor in upsampling_factors(scale):
            layers += [conv(n_feats, factor * factor * n_feats), nn.PixelShuffle(factor)]
        super().__init__(*layers)
