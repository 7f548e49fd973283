"""Crops of Cornell images for the detector (thesis Section 2.3.1) and the RG-D input.

The thesis crops 360x360 and feeds it without resizing ("Ours 360"), or resizes that crop to 224x224
("Ours 224"). A crop is a :class:`CropWindow`: a square of ``size`` pixels at ``(left, top)`` of the
image, resampled to ``output_size`` pixels.

Test-time crop (:func:`evaluation_crop`): a fixed window centred on the image centre plus an optional
fixed ``offset_px``; it never looks at the labels (several public codebases centre the crop on the
ground-truth rectangles at test time, which leaks the object's location). Cornell objects sit near the
image centre: on the reference subset (images 0100-0148) every positive rectangle's centre lies inside
the centred 360 window of a 640x480 image, so the default offset is ``(0, 0)``.
Training crop (:func:`training_crop`): the same window shifted by a seeded uniform jitter.

Coordinates are continuous pixel positions, x right, y down, the image's top-left corner at ``(0, 0)``
(pixel ``i`` covers ``[i, i + 1)``). Under this convention cropping subtracts ``(left, top)`` and
resizing multiplies by ``output_size / size`` exactly, which is also how ``cv2.resize`` maps pixel areas.
Ground-truth rectangles whose centre (mean of the 4 corners) leaves the crop are dropped and counted;
an image left without any positive is not scorable.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

CROP_SIZE_PX = 360
"""Side of the thesis's crop ("Ours 360"), pixels."""
RESIZED_SIZE_PX = 224
"""Side the crop is resized to for "Ours 224", pixels."""


@dataclass(frozen=True)
class CropWindow:
    """A ``size`` x ``size`` window at ``(left, top)`` of the image, resampled to ``output_size`` pixels."""

    left: int
    top: int
    size: int = CROP_SIZE_PX
    output_size: int = CROP_SIZE_PX

    @property
    def scale(self) -> float:
        """Crop pixels per image pixel: ``output_size / size``."""
        return self.output_size / self.size

    def to_crop(self, corners: np.ndarray) -> np.ndarray:
        """Image coordinates ``(..., 2)`` ``(x, y)`` -> crop coordinates (translate, then scale)."""
        return (np.asarray(corners, dtype=np.float64) - (self.left, self.top)) * self.scale

    def to_image(self, corners: np.ndarray) -> np.ndarray:
        """Crop coordinates ``(..., 2)`` -> image coordinates: the inverse of :meth:`to_crop`."""
        return np.asarray(corners, dtype=np.float64) / self.scale + (self.left, self.top)

    def check_inside(self, image_shape: tuple[int, ...]) -> None:
        """Raise ``ValueError`` unless the window lies inside an image of shape ``(H, W, ...)``."""
        height, width = image_shape[:2]
        if self.left < 0 or self.top < 0 or self.left + self.size > width or self.top + self.size > height:
            raise ValueError(
                f"crop of size {self.size} at (left={self.left}, top={self.top}) leaves the "
                f"{width}x{height} image; choose a smaller size or offset"
            )

    def apply(self, image: np.ndarray, interpolation: int = cv2.INTER_AREA) -> np.ndarray:
        """Crop an ``(H, W)`` or ``(H, W, C)`` image and resize it to ``output_size`` (``cv2.resize``,
        area interpolation by default). Raises ``ValueError`` when the window leaves the image."""
        self.check_inside(image.shape)
        crop = image[self.top : self.top + self.size, self.left : self.left + self.size]
        if self.output_size == self.size:
            return crop.copy()
        return cv2.resize(crop, (self.output_size, self.output_size), interpolation=interpolation)


@dataclass(frozen=True)
class CroppedSample:
    """A cropped image with the rectangles that stayed inside, in crop coordinates.

    ``rgb`` uint8 ``(S, S, 3)``, ``depth`` float32 ``(S, S)`` metres, ``positives`` / ``negatives``
    ``(P, 4, 2)`` / ``(Q, 4, 2)`` crop pixels with ``S = window.output_size``; ``*_dropped`` count the
    rectangles whose centre left the crop.
    """

    window: CropWindow
    rgb: np.ndarray
    depth: np.ndarray
    positives: np.ndarray
    negatives: np.ndarray
    positives_dropped: int
    negatives_dropped: int

    @property
    def scorable(self) -> bool:
        """Whether at least one positive stayed inside the crop (an image without one is not scored)."""
        return len(self.positives) > 0


def evaluation_crop(
    image_shape: tuple[int, int] = (480, 640),
    *,
    size: int = CROP_SIZE_PX,
    output_size: int | None = None,
    offset_px: tuple[int, int] = (0, 0),
) -> CropWindow:
    """The test-time window: centred on the image centre, shifted by the fixed ``offset_px = (dx, dy)``.

    It depends only on the image shape and the parameters, never on labels. ``output_size`` defaults to
    ``size`` (no resize, "Ours 360"); pass :data:`RESIZED_SIZE_PX` for "Ours 224".
    """
    height, width = image_shape
    window = CropWindow(
        left=(width - size) // 2 + offset_px[0],
        top=(height - size) // 2 + offset_px[1],
        size=size,
        output_size=size if output_size is None else output_size,
    )
    window.check_inside(image_shape)
    return window


def training_crop(
    rng: np.random.Generator,
    image_shape: tuple[int, int] = (480, 640),
    *,
    size: int = CROP_SIZE_PX,
    output_size: int | None = None,
    offset_px: tuple[int, int] = (0, 0),
    max_jitter_px: int = 40,
) -> CropWindow:
    """The evaluation window shifted by integer jitter uniform in ``[-max_jitter_px, max_jitter_px]`` per
    axis (drawn from ``rng``), clamped so that the window stays inside the image."""
    centre = evaluation_crop(image_shape, size=size, output_size=output_size, offset_px=offset_px)
    dx, dy = rng.integers(-max_jitter_px, max_jitter_px + 1, size=2)
    height, width = image_shape
    return CropWindow(
        left=int(np.clip(centre.left + dx, 0, width - size)),
        top=int(np.clip(centre.top + dy, 0, height - size)),
        size=size,
        output_size=centre.output_size,
    )


def crop_rectangles(corners: np.ndarray, window: CropWindow) -> tuple[np.ndarray, int]:
    """Map ``(N, 4, 2)`` image-pixel rectangles into the crop; drop those whose centre leaves it.

    Returns:
        the kept rectangles ``(M, 4, 2)`` in crop pixels, and ``N - M``, the number dropped.
    """
    return keep_centred_inside(window.to_crop(np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)),
                               window.output_size)


def keep_centred_inside(mapped: np.ndarray, size: int) -> tuple[np.ndarray, int]:
    """Of ``(N, 4, 2)`` rectangles in crop pixels, those whose centre lies in the ``size`` x ``size`` crop,
    and the number dropped."""
    centres = mapped.mean(axis=1)
    inside = ((centres >= 0) & (centres < size)).all(axis=1)
    return mapped[inside], int((~inside).sum())


def crop_sample(
    rgb: np.ndarray,
    depth: np.ndarray,
    positives: np.ndarray,
    negatives: np.ndarray,
    window: CropWindow,
) -> CroppedSample:
    """Crop (and resize) an image, its depth and its rectangles with one window."""
    kept_pos, dropped_pos = crop_rectangles(positives, window)
    kept_neg, dropped_neg = crop_rectangles(negatives, window)
    return CroppedSample(
        window=window,
        rgb=window.apply(rgb),
        depth=window.apply(np.asarray(depth, dtype=np.float32)),
        positives=kept_pos,
        negatives=kept_neg,
        positives_dropped=dropped_pos,
        negatives_dropped=dropped_neg,
    )


def rgd_input(
    rgb: np.ndarray, depth: np.ndarray, *, depth_range_m: tuple[float, float] | None = None
) -> np.ndarray:
    """RG-D image: float32 ``(H, W, 3)`` = (R / 255, G / 255, normalised depth), all in [0, 1].

    The blue channel of the uint8 ``(H, W, 3)`` RGB image is replaced by the depth ``(H, W)`` (metres):

    * ``depth_range_m=None`` (default): per-image min-max over the valid depth (finite and > 0), so the
      nearest valid pixel is 0 and the farthest 1; a constant depth gives 0;
    * ``depth_range_m=(near, far)``: the fixed metric range, ``(d - near) / (far - near)`` clipped to [0, 1].

    Invalid depth pixels (non-finite or <= 0) become 0.
    """
    rgb = np.asarray(rgb)
    depth = np.asarray(depth, dtype=np.float64)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb has shape {rgb.shape} and dtype {rgb.dtype}; expected uint8 (H, W, 3)")
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth has shape {depth.shape}; expected {rgb.shape[:2]}, the image's (H, W)")
    valid = np.isfinite(depth) & (depth > 0)
    if depth_range_m is None:
        near, far = (depth[valid].min(), depth[valid].max()) if valid.any() else (0.0, 0.0)
    else:
        near, far = depth_range_m
        if not far > near:
            raise ValueError(f"depth_range_m={depth_range_m}; expected (near, far) with far > near")
    span = far - near
    normalised = np.clip((depth - near) / span, 0.0, 1.0) if span > 0 else np.zeros_like(depth)
    out = np.empty(rgb.shape, dtype=np.float32)
    out[..., :2] = rgb[..., :2] / 255.0
    out[..., 2] = np.where(valid, normalised, 0.0)
    return out

