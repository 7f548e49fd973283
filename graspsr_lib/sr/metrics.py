"""PSNR and SSIM with the protocol as explicit arguments (channel, shave, data range).

Conventions (see ``docs/protocols.md``, "Super-resolution"):

* Inputs are expected already quantised to 8 bit (integers in [0, 255], any integer or float dtype):
  SR outputs are clipped and rounded before the metric. Use :func:`quantize_8bit` to do it; the
  metrics themselves never round.
* ``channel="y"``: the Y channel of BT.601, ``Y = 16 + (65.481 R + 128.553 G + 24.966 B)`` with R, G, B
  in [0, 1] (MATLAB ``rgb2ycbcr``), computed in float (unrounded) from RGB ``(H, W, 3)`` inputs.
  A grey ``(H, W)`` input is taken as Y itself (the benchmark grey convention), not converted to the
  16-235 range of a grey RGB image.
* ``channel="rgb"``: all channels; PSNR from the MSE over every pixel and channel together (EDSR
  convention), SSIM as the mean of the per-channel SSIMs (BasicSR convention).
* ``shave``: pixels removed from each of the four borders before the metric.
* PSNR of identical images is ``inf``.
* SSIM as the MATLAB reference ``ssim_index.m``: 11 x 11 Gaussian window with sigma 1.5,
  ``C1 = (0.01 L)^2``, ``C2 = (0.03 L)^2`` with ``L = data_range``, the map computed on the "valid"
  region only (5 pixels inside the shaved image), then averaged; no automatic downsampling.
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from scipy import ndimage

Channel = Literal["rgb", "y"]

BT601_Y_OFFSET = 16.0
BT601_Y_WEIGHTS = (65.481, 128.553, 24.966)
"""BT.601 luma weights for R, G, B in [0, 1], giving Y in [16, 235] (MATLAB ``rgb2ycbcr``)."""

SSIM_WINDOW_SIZE = 11
SSIM_SIGMA = 1.5
SSIM_K1 = 0.01
SSIM_K2 = 0.03


def quantize_8bit(image: np.ndarray) -> np.ndarray:
    """Clip to [0, 255] and round half away from zero (as MATLAB's ``uint8()``), giving uint8.

    The input is in [0, 255] units. Note that ``np.round`` and ``torch.round`` round half to even;
    the two differ only at exact .5 values.
    """
    array = np.asarray(image, dtype=np.float64)
    if np.isnan(array).any():
        raise ValueError(f"quantize_8bit: image of shape {array.shape} contains NaN")
    return np.floor(np.clip(array, 0.0, 255.0) + 0.5).astype(np.uint8)


def rgb_to_y(image: np.ndarray, *, data_range: float = 255.0) -> np.ndarray:
    """BT.601 luma of an RGB image ``(..., 3)`` in [0, data_range]; float64 ``(...)`` in the same units.

    ``Y = data_range * (16 + 65.481 r + 128.553 g + 24.966 b) / 255`` with ``r = R / data_range``;
    for ``data_range=255``: ``Y = 16 + (65.481 R + 128.553 G + 24.966 B) / 255``. Not rounded.
    """
    array = np.asarray(image, dtype=np.float64)
    if array.ndim < 1 or array.shape[-1] != 3:
        raise ValueError(f"rgb_to_y: expected an RGB image of shape (..., 3), got {array.shape}")
    weights = np.asarray(BT601_Y_WEIGHTS) / 255.0
    return array @ weights + BT601_Y_OFFSET * data_range / 255.0


def y_channel(image: np.ndarray, *, data_range: float = 255.0) -> np.ndarray:
    """Y of an image by the benchmark convention: ``(H, W)`` grey is Y itself, ``(H, W, 3)`` -> BT.601."""
    array = np.asarray(image)
    if array.ndim == 2:
        return array.astype(np.float64)
    if array.ndim == 3 and array.shape[2] == 3:
        return rgb_to_y(array, data_range=data_range)
    raise ValueError(f"y_channel: expected (H, W) grey or (H, W, 3) RGB, got shape {array.shape}")


def shave_border(image: np.ndarray, shave: int) -> np.ndarray:
    """Remove ``shave`` pixels from each of the four borders of ``(H, W)`` or ``(H, W, C)``."""
    if int(shave) != shave or shave < 0:
        raise ValueError(f"shave must be a non-negative integer, got {shave!r}")
    shave = int(shave)
    height, width = image.shape[:2]
    if 2 * shave >= height or 2 * shave >= width:
        raise ValueError(f"shave={shave} leaves nothing of an image of shape {image.shape}")
    if shave == 0:
        return image
    return image[shave:-shave, shave:-shave]


def psnr(
    pred: np.ndarray,
    target: np.ndarray,
    *,
    channel: Channel,
    shave: int,
    data_range: float = 255.0,
) -> float:
    """Peak signal-to-noise ratio in dB, ``10 log10(data_range^2 / MSE)``; ``inf`` when identical.

    ``pred`` and ``target``: same shape, ``(H, W)`` grey or ``(H, W, 3)`` RGB, 8-bit quantised values
    in [0, data_range]. See the module docstring for ``channel`` and ``shave``.
    """
    a, b = _prepared(pred, target, channel, shave, data_range, "psnr")
    mse = float(np.mean((a - b) ** 2))
    if mse == 0.0:
        return float("inf")
    return float(10.0 * np.log10(data_range**2 / mse))


def ssim(
    pred: np.ndarray,
    target: np.ndarray,
    *,
    channel: Channel,
    shave: int,
    data_range: float = 255.0,
) -> float:
    """Structural similarity as the MATLAB reference ``ssim_index.m`` (see the module docstring).

    ``pred`` and ``target``: same shape, ``(H, W)`` or ``(H, W, 3)``, 8-bit quantised values in
    [0, data_range]; after shaving, each side must be at least 11 pixels.
    """
    a, b = _prepared(pred, target, channel, shave, data_range, "ssim")
    if min(a.shape[:2]) < SSIM_WINDOW_SIZE:
        raise ValueError(
            f"ssim: image of shape {a.shape} after shave={shave} is smaller than the "
            f"{SSIM_WINDOW_SIZE}x{SSIM_WINDOW_SIZE} window"
        )
    if a.ndim == 2:
        return _ssim_2d(a, b, data_range)
    return float(np.mean([_ssim_2d(a[..., c], b[..., c], data_range) for c in range(a.shape[2])]))


def gaussian_window(size: int = SSIM_WINDOW_SIZE, sigma: float = SSIM_SIGMA) -> np.ndarray:
    """1-D Gaussian taps summing to one; the outer product is MATLAB ``fspecial('gaussian', size, sigma)``."""
    x = np.arange(size, dtype=np.float64) - (size - 1) / 2.0
    taps = np.exp(-(x**2) / (2.0 * sigma**2))
    return taps / taps.sum()


def _ssim_2d(a: np.ndarray, b: np.ndarray, data_range: float) -> float:
    c1 = (SSIM_K1 * data_range) ** 2
    c2 = (SSIM_K2 * data_range) ** 2
    mu_a = _filter_valid(a)
    mu_b = _filter_valid(b)
    var_a = _filter_valid(a * a) - mu_a**2
    var_b = _filter_valid(b * b) - mu_b**2
    cov = _filter_valid(a * b) - mu_a * mu_b
    ssim_map = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / (
        (mu_a**2 + mu_b**2 + c1) * (var_a + var_b + c2)
    )
    return float(np.mean(ssim_map))


def _filter_valid(image: np.ndarray) -> np.ndarray:
    """Gaussian-weighted local mean on the 'valid' region (MATLAB ``filter2(w, x, 'valid')``)."""
    taps = gaussian_window()
    smoothed = ndimage.correlate1d(image, taps, axis=0, mode="constant")
    smoothed = ndimage.correlate1d(smoothed, taps, axis=1, mode="constant")
    r = SSIM_WINDOW_SIZE // 2
    return smoothed[r:-r, r:-r]


def _prepared(
    pred: np.ndarray, target: np.ndarray, channel: str, shave: int, data_range: float, name: str
) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(pred)
    b = np.asarray(target)
    if a.shape != b.shape:
        raise ValueError(f"{name}: pred shape {a.shape} does not match target shape {b.shape}")
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise ValueError(f"{name}: expected (H, W) grey or (H, W, 3) RGB images, got shape {a.shape}")
    if not data_range > 0:
        raise ValueError(f"{name}: data_range must be positive, got {data_range!r}")
    if channel == "y":
        a, b = y_channel(a, data_range=data_range), y_channel(b, data_range=data_range)
    elif channel == "rgb":
        a, b = a.astype(np.float64), b.astype(np.float64)
    else:
        raise ValueError(f"{name}: channel must be 'rgb' or 'y', got {channel!r}")
    return shave_border(a, shave), shave_border(b, shave)
