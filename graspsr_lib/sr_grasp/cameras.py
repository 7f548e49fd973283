"""Low-resolution grasp cameras made from the 360x360 test crops.

* ``x1``: the 360 crop itself (the high-resolution camera of the thesis).
* ``x2``, ``x4``: the crop MATLAB-bicubic-downsampled by 2 and 4 (:func:`graspsr_lib.sr.protocol.bicubic_downscale`,
  antialiased Keys cubic, per-pass 8-bit rounding: the convention of Chapter III's LR images), 180 and 90 px.
* ``low-cost``: x4 with the blur and noise of the NTIRE 2018 mild track (:mod:`graspsr_lib.sr.degradations`:
  anisotropic Gaussian blur and additive Gaussian noise drawn from the mild ranges) without its misalignment
  (a camera's image is aligned with its own labels; the shift is set to 0), seeded per image.

Every camera image is a function of the crop, the camera and (low-cost only) the seed and image id, so every
restoration method meets the same low-resolution image.
"""
from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

import cv2
import numpy as np

from graspsr_lib.grasp.crop import CROP_SIZE_PX, CropWindow, CroppedSample
from graspsr_lib.sr.degradations import degrade, draw_params
from graspsr_lib.sr.protocol import bicubic_downscale

LOW_COST_TRACK = "mild"
"""The NTIRE 2018 track whose blur and noise ranges the low-cost camera draws from."""


@dataclass(frozen=True)
class Camera:
    """A grasp camera: ``name``, downsampling ``scale`` of the 360 crop (1, 2 or 4) and ``low_cost`` (blur and
    noise of :data:`LOW_COST_TRACK`, scale 4 only)."""

    name: str
    scale: int
    low_cost: bool = False

    def __post_init__(self) -> None:
        if self.scale not in (1, 2, 4):
            raise ValueError(f"Camera {self.name!r}: scale {self.scale!r}; expected 1, 2 or 4")
        if self.low_cost and self.scale != 4:
            raise ValueError(f"Camera {self.name!r}: a low-cost camera is x4 (the mild track), got scale {self.scale}")

    @property
    def size_px(self) -> int:
        """Side of this camera's view of the 360 crop, pixels."""
        return CROP_SIZE_PX // self.scale

    def describe(self) -> str:
        if self.scale == 1:
            return "the 360x360 crop (high resolution)"
        how = (f"blur and noise of the NTIRE 2018 {LOW_COST_TRACK} track (no shift), then x4"
               if self.low_cost else f"MATLAB bicubic x{self.scale}")
        return f"{self.size_px}x{self.size_px}: {how}"


CAMERAS: tuple[Camera, ...] = (Camera("x1", 1), Camera("x2", 2), Camera("x4", 4), Camera("low-cost", 4, low_cost=True))
"""The columns of the table, in order."""


def camera_named(name: str) -> Camera:
    """The :data:`CAMERAS` entry called ``name``; ``ValueError`` listing them."""
    for camera in CAMERAS:
        if camera.name == name:
            return camera
    raise ValueError(f"camera {name!r}: expected one of {[c.name for c in CAMERAS]}")


def low_cost_seed(seed: int, image_id: int) -> int:
    """Seed of the low-cost camera's blur and noise for one image: stable across runs and image order."""
    digest = hashlib.sha256(f"{int(seed)}\0low-cost\0{int(image_id)}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def camera_image(crop_rgb: np.ndarray, camera: Camera, *, seed: int = 0, image_id: int = 0) -> np.ndarray:
    """What ``camera`` sees of a uint8 ``(360, 360, 3)`` crop: uint8 ``(360 / s, 360 / s, 3)``.

    ``seed`` and ``image_id`` decide the low-cost camera's blur and noise (:func:`low_cost_seed`)."""
    rgb = np.asarray(crop_rgb)
    if rgb.dtype != np.uint8 or rgb.shape != (CROP_SIZE_PX, CROP_SIZE_PX, 3):
        raise ValueError(f"camera {camera.name!r}: crop of shape {rgb.shape} and dtype {rgb.dtype}; "
                         f"expected uint8 ({CROP_SIZE_PX}, {CROP_SIZE_PX}, 3)")
    if camera.scale == 1:
        return rgb.copy()
    if not camera.low_cost:
        return bicubic_downscale(rgb, camera.scale, rounding="per_pass")
    params = draw_params(LOW_COST_TRACK, np.random.default_rng(low_cost_seed(seed, image_id)))
    params = dataclasses.replace(params, shift_y_px=0.0, shift_x_px=0.0)
    return degrade(rgb, params)


def low_resolution_sample(sample: CroppedSample, lr_rgb: np.ndarray) -> CroppedSample:
    """``sample`` (a 360 crop) as seen at the low resolution of ``lr_rgb`` ``(S, S, 3)``: the image replaced,
    depth area-resized, rectangles scaled by ``S / 360`` (for a detector working at ``S``; the rectangle
    metric is scale invariant, so outcomes are comparable with those at 360)."""
    size = lr_rgb.shape[0]
    if lr_rgb.shape != (size, size, 3) or CROP_SIZE_PX % size:
        raise ValueError(f"low-resolution image of shape {lr_rgb.shape}; expected (S, S, 3) with S dividing "
                         f"{CROP_SIZE_PX}")
    factor = size / CROP_SIZE_PX
    window = CropWindow(sample.window.left, sample.window.top, size=sample.window.size, output_size=size)
    depth = cv2.resize(sample.depth, (size, size), interpolation=cv2.INTER_AREA)
    return dataclasses.replace(sample, window=window, rgb=lr_rgb, depth=depth,
                               positives=sample.positives * factor, negatives=sample.negatives * factor)


def restored_sample(sample: CroppedSample, restored_rgb: np.ndarray) -> CroppedSample:
    """``sample`` with its image replaced by a restored uint8 ``(360, 360, 3)`` image (labels unchanged)."""
    if restored_rgb.shape != sample.rgb.shape or restored_rgb.dtype != np.uint8:
        raise ValueError(f"restored image of shape {restored_rgb.shape} and dtype {restored_rgb.dtype}; "
                         f"expected uint8 {sample.rgb.shape}, the crop's")
    return dataclasses.replace(sample, rgb=restored_rgb)
