"""Synthetic NTIRE 2018 track 2 ("mild") and track 3 ("difficult") degradations, x4.

Used when the real ``DIV2K_*_LR_mild`` / ``DIV2K_*_LR_difficult`` files are absent. What is known
publicly about the real tracks, and what this generator takes from it:

* The NTIRE 2018 challenge report (Timofte et al., CVPR Workshops 2018) describes tracks 2-4 as
  "realistic unknown downgrading operators simulating camera image acquisition pipeline", learnable
  from the provided LR/HR training pairs; the operators themselves were not published.
* The thesis (Sections 1.0.2 and 3.3.1): track 2 is x4 "with unknown blur kernels and mild noise";
  track 3 has "similar level of noise ... but with relatively severe unknown blur".
* The thesis (Section 3.3.2) and the dataset layout notes: the track 2/3 inputs are not pixel-aligned
  with the x4 bicubic downsampled HR, which is why the inputs are registered before training.

So each image gets its own anisotropic Gaussian blur, Gaussian noise and a random sub-pixel
translation; "difficult" draws its blur from a wider, stronger range than "mild", with the same
noise range (as the thesis describes) and the same shift range. This is a stand-in with the same
structure (blur + noise + misalignment, x4), not a reproduction of the real operators: numbers
measured on it are not comparable with the thesis's Tables 3.2, 3.4 and 3.5.

Pipeline of :func:`degrade` on ``modcrop(hr, scale)`` (uint8 ``(H, W, 3)`` or ``(H, W)``), in float:

1. blur with the anisotropic Gaussian kernel (:func:`gaussian_kernel`), symmetric padding;
2. translate by ``(shift_y_px, shift_x_px)`` HR pixels with bicubic interpolation
   (:func:`graspsr_lib.sr.registration.shift_image`: Keys' cubic, a = -0.5; content moves by
   ``+shift``, i.e. down and to the right for positive values);
3. downsample by ``scale`` with MATLAB's bicubic ``imresize`` *with* antialiasing (the same resize as
   the DIV2K ``LR_bicubic`` files), so that the generator's blur comes on top of the bicubic one and a
   zero degradation gives exactly ``bicubic_downscale(hr, scale, rounding="final")``;
4. add i.i.d. Gaussian noise of ``noise_sigma`` grey levels (8-bit units) to every LR pixel and
   channel, from ``np.random.default_rng(noise_seed)``;
5. clip and round to uint8 (:func:`graspsr_lib.sr.metrics.quantize_8bit`).

Because the downsampling is the antialiased bicubic of the targets, the degraded image registered
to ``bicubic_downscale(hr)`` is displaced by ``(shift_y_px, shift_x_px) / scale`` LR pixels; with
the sign convention of :mod:`graspsr_lib.sr.registration` the estimated correction is
``-(shift_y_px, shift_x_px) / scale``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal, cast

import numpy as np
from scipy import signal

from graspsr_lib.sr.metrics import quantize_8bit
from graspsr_lib.sr.protocol import modcrop
from graspsr_lib.sr.registration import shift_image
from graspsr_lib.sr.resize import imresize

Track = Literal["mild", "difficult"]

SCALE = 4
"""Downsampling factor of NTIRE 2018 tracks 2 and 3."""

KERNEL_RADIUS_SIGMAS = 3.0
"""Blur kernels are truncated at this many (largest) standard deviations from the centre."""

MILD_KERNEL_SIGMA_PX = (0.5, 2.0)
DIFFICULT_KERNEL_SIGMA_PX = (2.0, 4.0)
"""Ranges (HR pixels) from which each of the two principal standard deviations is drawn uniformly."""

NOISE_SIGMA_GREY_LEVELS = (1.0, 5.0)
"""Range (8-bit grey levels) of the LR noise standard deviation, the same for both tracks."""

MAX_SHIFT_HR_PX = 4.0
"""Each shift component is drawn uniformly from [-MAX_SHIFT_HR_PX, MAX_SHIFT_HR_PX] HR px (1 LR px)."""

NOISE_SEED_BOUND = 2**32
"""Noise seeds are drawn from [0, NOISE_SEED_BOUND)."""


@dataclass(frozen=True)
class TrackSetting:
    """Ranges one track draws its per-image parameters from (uniform distributions)."""

    kernel_sigma_px: tuple[float, float]
    noise_sigma: tuple[float, float]
    max_shift_px: float
    description: str


TRACK_SETTINGS: dict[str, TrackSetting] = {
    "mild": TrackSetting(
        kernel_sigma_px=MILD_KERNEL_SIGMA_PX,
        noise_sigma=NOISE_SIGMA_GREY_LEVELS,
        max_shift_px=MAX_SHIFT_HR_PX,
        description="NTIRE 2018 track 2 stand-in: mild anisotropic blur, mild noise, sub-pixel misalignment",
    ),
    "difficult": TrackSetting(
        kernel_sigma_px=DIFFICULT_KERNEL_SIGMA_PX,
        noise_sigma=NOISE_SIGMA_GREY_LEVELS,
        max_shift_px=MAX_SHIFT_HR_PX,
        description="NTIRE 2018 track 3 stand-in: strong anisotropic blur, the same noise and misalignment",
    ),
}
"""Track name -> the ranges it draws from; "difficult" has the stronger blur."""


@dataclass(frozen=True)
class DegradationParams:
    """Everything needed to regenerate one degraded image from its HR image.

    ``kernel_sigma_x``, ``kernel_sigma_y``: principal standard deviations of the Gaussian blur (HR
    pixels, >= 0); ``kernel_angle_rad``: angle of the ``sigma_x`` axis from the image x axis (columns)
    towards the y axis (rows, downwards); ``kernel_size``: odd side of the square kernel (1 = no
    blur); ``shift_y_px``, ``shift_x_px``: content translation in HR pixels (positive = down / right);
    ``noise_sigma``: LR noise standard deviation in 8-bit grey levels; ``scale``: downsampling factor;
    ``noise_seed``: seed of ``np.random.default_rng`` for the noise.
    """

    track: Track
    kernel_sigma_x: float
    kernel_sigma_y: float
    kernel_angle_rad: float
    kernel_size: int
    shift_y_px: float
    shift_x_px: float
    noise_sigma: float
    noise_seed: int
    scale: int = SCALE

    def __post_init__(self) -> None:
        _check_track(self.track)
        for name in ("kernel_sigma_x", "kernel_sigma_y", "noise_sigma"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"DegradationParams.{name} must be a finite number >= 0, got {value!r}")
        for name in ("kernel_angle_rad", "shift_y_px", "shift_x_px"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"DegradationParams.{name} must be a finite number, got {value!r}")
        if not (_is_int(self.kernel_size) and self.kernel_size >= 1 and self.kernel_size % 2 == 1):
            raise ValueError(
                f"DegradationParams.kernel_size must be an odd integer >= 1, got {self.kernel_size!r}"
            )
        if not (_is_int(self.scale) and self.scale >= 1):
            raise ValueError(f"DegradationParams.scale must be an integer >= 1, got {self.scale!r}")
        if not (_is_int(self.noise_seed) and self.noise_seed >= 0):
            raise ValueError(f"DegradationParams.noise_seed must be an integer >= 0, got {self.noise_seed!r}")

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dict of the fields; :meth:`from_dict` inverts it."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DegradationParams:
        """Rebuild from :meth:`as_dict`'s output; unknown or missing keys are errors."""
        names = {field.name for field in dataclasses.fields(cls)}
        required = {field.name for field in dataclasses.fields(cls) if field.default is dataclasses.MISSING}
        unknown = sorted(set(values) - names)
        missing = sorted(required - set(values))
        if unknown or missing:
            raise ValueError(f"DegradationParams.from_dict: unknown keys {unknown}, missing keys {missing}")
        return cls(**values)


def kernel_size_for(sigma_x: float, sigma_y: float) -> int:
    """Odd kernel side covering ``KERNEL_RADIUS_SIGMAS`` of the larger sigma: ``2 ceil(3 max) + 1``."""
    return 2 * math.ceil(KERNEL_RADIUS_SIGMAS * max(sigma_x, sigma_y)) + 1


def gaussian_kernel(sigma_x: float, sigma_y: float, angle_rad: float, size: int) -> np.ndarray:
    """Anisotropic Gaussian ``(size, size)`` float64 kernel summing to one, centred on the middle pixel.

    Covariance ``R diag(sigma_x^2, sigma_y^2) R^T`` with ``R`` the rotation by ``angle_rad`` in
    (x = column, y = row) coordinates. A sigma of zero is a delta along that axis (the sampled
    density is concentrated on the pixels of the axis); both zero (or ``size == 1``) gives the
    identity kernel. Centrally symmetric, so convolution and correlation coincide.
    """
    if not (_is_int(size) and size >= 1 and size % 2 == 1):
        raise ValueError(f"gaussian_kernel: size must be an odd integer >= 1, got {size!r}")
    radius = size // 2
    offsets = np.arange(-radius, radius + 1, dtype=np.float64)
    y, x = np.meshgrid(offsets, offsets, indexing="ij")
    cos, sin = math.cos(angle_rad), math.sin(angle_rad)
    along = cos * x + sin * y
    across = -sin * x + cos * y
    exponent = _axis_exponent(along, sigma_x) + _axis_exponent(across, sigma_y)
    kernel = np.exp(-(exponent - exponent.min()))
    return kernel / kernel.sum()


def draw_params(track: str, rng: np.random.Generator, *, shift_factor: float = 1.0) -> DegradationParams:
    """Draw one image's parameters from ``TRACK_SETTINGS[track]`` (uniform ranges, angle in [0, pi)).

    ``shift_factor`` (> 0) scales the misalignment range: each shift component is drawn from
    ``[-f * max_shift_px, f * max_shift_px]`` HR px. 1 is the default setting (at most 1 LR px); larger
    values give the harder setting in which registration matters more (see ``docs/protocols.md``).
    With ``shift_factor = 1`` the draws are exactly those of the default setting.
    """
    setting = TRACK_SETTINGS[_check_track(track)]
    if isinstance(shift_factor, bool) or not isinstance(shift_factor, (int, float)) or not shift_factor > 0:
        raise ValueError(f"draw_params: shift_factor must be a number > 0, got {shift_factor!r}")
    max_shift = setting.max_shift_px * float(shift_factor)
    sigma_x, sigma_y = (float(v) for v in rng.uniform(*setting.kernel_sigma_px, size=2))
    angle = float(rng.uniform(0.0, math.pi))
    shift_y, shift_x = (float(v) for v in rng.uniform(-max_shift, max_shift, size=2))
    noise = float(rng.uniform(*setting.noise_sigma))
    return DegradationParams(
        track=cast(Track, track),
        kernel_sigma_x=sigma_x,
        kernel_sigma_y=sigma_y,
        kernel_angle_rad=angle,
        kernel_size=kernel_size_for(sigma_x, sigma_y),
        shift_y_px=shift_y,
        shift_x_px=shift_x,
        noise_sigma=noise,
        noise_seed=int(rng.integers(NOISE_SEED_BOUND)),
    )


def degrade(hr: np.ndarray, params: DegradationParams) -> np.ndarray:
    """Degraded LR image of ``hr`` (module docstring): uint8 ``(H // s, W // s[, 3])``, ``s = params.scale``.

    ``hr``: uint8 ``(H, W, 3)`` RGB or ``(H, W)`` grey with ``H, W >= s``; cropped to a multiple of
    ``s`` first (:func:`graspsr_lib.sr.protocol.modcrop`).
    """
    image = modcrop(_check_hr(hr, params.scale), params.scale).astype(np.float64)
    kernel = gaussian_kernel(
        params.kernel_sigma_x, params.kernel_sigma_y, params.kernel_angle_rad, params.kernel_size
    )
    blurred = _convolve_symmetric(image, kernel)
    shifted = shift_image(blurred, params.shift_y_px, params.shift_x_px)
    lr_shape = (image.shape[0] // params.scale, image.shape[1] // params.scale)
    lr = imresize(shifted, output_shape=lr_shape)
    if params.noise_sigma > 0:
        lr = lr + np.random.default_rng(params.noise_seed).normal(0.0, params.noise_sigma, size=lr.shape)
    return quantize_8bit(lr)


def degrade_image(hr: np.ndarray, track: str, seed: int, *, shift_factor: float = 1.0
                  ) -> tuple[np.ndarray, DegradationParams]:
    """Draw parameters with ``np.random.default_rng(seed)`` and degrade ``hr``: ``(lr, params)``.

    ``shift_factor``: see :func:`draw_params`.
    """
    _check_track(track)
    if not (_is_int(seed) and seed >= 0):
        raise ValueError(f"degrade_image: seed must be an integer >= 0, got {seed!r}")
    params = draw_params(track, np.random.default_rng(seed), shift_factor=shift_factor)
    return degrade(hr, params), params


def _axis_exponent(distance: np.ndarray, sigma: float) -> np.ndarray:
    """``d^2 / (2 sigma^2)``; for ``sigma == 0`` zero on the axis and infinite off it."""
    if sigma > 0:
        return distance**2 / (2.0 * sigma**2)
    on_axis = np.isclose(distance, 0.0, atol=1e-9)
    return np.where(on_axis, 0.0, np.inf)


def _convolve_symmetric(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """``image`` (H, W[, C]) convolved with a centrally symmetric kernel, symmetric padding, same size."""
    radius = kernel.shape[0] // 2
    if radius == 0:
        return image * kernel[0, 0]
    pad = [(radius, radius), (radius, radius)] + [(0, 0)] * (image.ndim - 2)
    padded = np.pad(image, pad, mode="symmetric")
    taps = kernel if image.ndim == 2 else kernel[:, :, None]
    return signal.fftconvolve(padded, taps, mode="valid", axes=(0, 1))


def _check_hr(hr: np.ndarray, scale: int) -> np.ndarray:
    array = np.asarray(hr)
    if array.dtype != np.uint8:
        raise TypeError(f"degrade: hr must be a uint8 image, got dtype {array.dtype}")
    if not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] == 3)):
        raise ValueError(f"degrade: hr must be (H, W, 3) RGB or (H, W) grey, got shape {array.shape}")
    if array.shape[0] < scale or array.shape[1] < scale:
        raise ValueError(f"degrade: hr of shape {array.shape} is smaller than the scale {scale}")
    return array


def _check_track(track: str) -> str:
    if track not in TRACK_SETTINGS:
        raise ValueError(f"unknown track {track!r}: expected one of {sorted(TRACK_SETTINGS)}")
    return track


def _is_int(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)

