"""The benchmark routes behind the published bicubic numbers, as callable functions.

Two routes, each with its own published values (``docs/protocols.md``):

* :func:`bicubic_baseline`, the classic route: crop HR to a multiple of the scale, take Y, MATLAB
  bicubic down by 1/scale and up by scale in float, round to 8 bit, compare with the rounded Y of HR
  (Set5 x2/x3/x4: 33.66/30.39/28.42 dB, SSIM 0.9299/0.8682/0.8104 with shave = scale);
* :func:`lr_upscale_baseline`: upscale a provided 8-bit RGB LR file, round, compare with the
  cropped HR (Set5 x2 about 33.65 dB on Y).

``round_y`` (default True) rounds Y to 8 bit before anything else, as MATLAB's ``rgb2ycbcr`` does on
a uint8 image; the published values come from that (with it the Set5 numbers agree to the printed
digits; with float Y they are 0.002-0.006 dB and 0.0001-0.0003 SSIM lower).

:func:`bicubic_downscale` is how the provided LR files were made: MATLAB bicubic of the cropped
8-bit HR. ``rounding="per_pass"`` is MATLAB's uint8 path (round after each dimension), which
reproduces the DIV2K ``LR_bicubic`` and Set5 x2/x3/x4 files bit for bit; ``"final"`` (float resize,
one rounding) reproduces the Set5 x8 files of the reference subset bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from graspsr_lib.sr.metrics import Channel, psnr, quantize_8bit, rgb_to_y, ssim
from graspsr_lib.sr.resize import imresize, imresize_uint8

Rounding = Literal["per_pass", "final"]


@dataclass(frozen=True)
class SRScore:
    """One image's PSNR (dB) and SSIM with the protocol that produced them."""

    psnr_db: float
    ssim: float
    scale: int
    channel: Channel
    shave: int
    route: str


def modcrop(image: np.ndarray, scale: int) -> np.ndarray:
    """Crop ``(H, W)`` or ``(H, W, C)`` to ``(H - H mod scale, W - W mod scale)``, keeping the top-left."""
    _check_scale(scale)
    height, width = image.shape[:2]
    return image[: height - height % scale, : width - width % scale]


def bicubic_downscale(hr: np.ndarray, scale: int, *, rounding: Rounding = "per_pass") -> np.ndarray:
    """8-bit LR image as the benchmark and DIV2K ``LR_bicubic`` files: MATLAB bicubic of ``modcrop(hr)``.

    ``hr``: uint8 ``(H, W)`` or ``(H, W, 3)``. Returns uint8 ``(H // s, W // s[, 3])``.
    ``rounding``: ``"per_pass"`` (MATLAB on uint8 input) or ``"final"`` (float, one rounding).
    """
    cropped = modcrop(_as_uint8(hr, "hr"), scale)
    return _resize_8bit(cropped, (cropped.shape[0] // scale, cropped.shape[1] // scale), rounding)


def bicubic_baseline(
    hr: np.ndarray, scale: int, *, channel: Channel, shave: int, round_y: bool = True
) -> SRScore:
    """Bicubic baseline by the classic route (module docstring).

    ``hr``: uint8 ``(H, W, 3)`` RGB or ``(H, W)`` grey (grey is its own Y). With ``channel="y"`` the
    resizing runs on Y (float, rounded first if ``round_y``); with ``channel="rgb"`` on R, G, B.
    """
    cropped = modcrop(_as_uint8(hr, "hr"), scale)
    signal = _channel_signal(cropped, channel, round_y)
    hr_shape = cropped.shape[:2]
    lr = imresize(signal, output_shape=(hr_shape[0] // scale, hr_shape[1] // scale))
    restored = quantize_8bit(imresize(lr, output_shape=hr_shape))
    reference = quantize_8bit(signal)
    return _score(
        restored, reference, scale, channel, shave,
        route=f"classic: modcrop, {_signal_note(channel, round_y)}, float bicubic down and up, round",
    )


def lr_upscale_baseline(
    hr: np.ndarray,
    lr: np.ndarray,
    scale: int,
    *,
    channel: Channel,
    shave: int,
    round_y: bool = True,
    rounding: Rounding = "per_pass",
) -> SRScore:
    """Bicubic baseline from a provided 8-bit LR file: MATLAB bicubic ``lr`` x scale vs the cropped HR.

    ``hr``: uint8 ``(H, W[, 3])``; ``lr``: uint8 ``(h, w[, 3])`` with ``h * scale <= H``. The upscaled
    image is 8-bit (``rounding`` as in :func:`bicubic_downscale`); Y, if asked, is taken from both
    8-bit images and rounded if ``round_y``.
    """
    _check_scale(scale)
    hr_array, lr_array = _as_uint8(hr, "hr"), _as_uint8(lr, "lr")
    hr_shape = (lr_array.shape[0] * scale, lr_array.shape[1] * scale)
    if hr_array.shape[0] < hr_shape[0] or hr_array.shape[1] < hr_shape[1]:
        raise ValueError(
            f"lr_upscale_baseline: LR of shape {lr_array.shape} x{scale} is larger than HR {hr_array.shape}"
        )
    restored = _resize_8bit(lr_array, hr_shape, rounding)
    reference = hr_array[: hr_shape[0], : hr_shape[1]]
    return _score(
        _channel_signal(restored, channel, round_y),
        _channel_signal(reference, channel, round_y),
        scale, channel, shave,
        route=f"provided 8-bit LR, bicubic up ({rounding} rounding), {_signal_note(channel, round_y)}",
    )


def _score(
    restored: np.ndarray, reference: np.ndarray, scale: int, channel: Channel, shave: int, route: str
) -> SRScore:
    """Metrics of two prepared signals: Y ``(H, W)`` (taken as is) or RGB ``(H, W, 3)``."""
    return SRScore(
        psnr_db=psnr(restored, reference, channel=channel, shave=shave),
        ssim=ssim(restored, reference, channel=channel, shave=shave),
        scale=scale,
        channel=channel,
        shave=shave,
        route=route,
    )


def _channel_signal(image: np.ndarray, channel: Channel, round_y: bool) -> np.ndarray:
    """Float signal the route resizes: Y (grey is its own Y) or the RGB channels."""
    if channel == "rgb":
        return image.astype(np.float64)
    if channel != "y":
        raise ValueError(f"channel must be 'rgb' or 'y', got {channel!r}")
    if image.ndim == 2:
        return image.astype(np.float64)
    y = rgb_to_y(image)
    return quantize_8bit(y).astype(np.float64) if round_y else y


def _signal_note(channel: Channel, round_y: bool) -> str:
    if channel == "rgb":
        return "RGB"
    return "rounded Y" if round_y else "float Y"


def _resize_8bit(image: np.ndarray, shape: tuple[int, int], rounding: Rounding) -> np.ndarray:
    if rounding == "per_pass":
        return imresize_uint8(image, output_shape=shape)
    if rounding == "final":
        return quantize_8bit(imresize(image, output_shape=shape))
    raise ValueError(f"rounding must be 'per_pass' or 'final', got {rounding!r}")


def _as_uint8(image: np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(image)
    if array.dtype != np.uint8:
        raise TypeError(f"{name}: expected a uint8 image, got dtype {array.dtype}")
    if not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] == 3)):
        raise ValueError(f"{name}: expected (H, W) grey or (H, W, 3) RGB, got shape {array.shape}")
    return array


def _check_scale(scale: int) -> None:
    if int(scale) != scale or scale < 1:
        raise ValueError(f"scale must be a positive integer, got {scale!r}")
