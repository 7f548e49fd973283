"""Training augmentation for the detector: rotation, translation and flip of the 360 crop (Section 2.3.1).

The thesis trains on crops "augmented by random rotations, translations and flips" and redraws them every
epoch. One augmentation is a :class:`CropTransform`: a similarity of the image plane, applied to the
pixels and to the rectangles' corners by the same matrix, so that labels follow the image exactly.

Construction, in continuous pixel coordinates (x right, y down, pixel ``i`` covering ``[i, i + 1)``, as in
:mod:`graspsr_lib.grasp.crop`): take the centre ``c`` of the evaluation window, moved by a translation
``(dx, dy)``; rotate the image about ``c`` by ``phi`` (anticlockwise as displayed, the angle convention of
:mod:`graspsr_lib.grasp.rectangles`); optionally mirror left-right about ``c``; then place ``c`` at the
centre of a ``size`` x ``size`` crop. ``p' = F R (p - c) + size / 2``. For "Ours 224" the 360 crop is then
resized to 224 with area interpolation, exactly as :meth:`~graspsr_lib.grasp.crop.CropWindow.apply` does at
test time, and the corners are scaled by ``224 / 360``.

Pixels that the rotation brings in from outside the image are filled by reflection (``BORDER_REFLECT_101``:
Cornell's backgrounds are a plain table). Depth is resampled with nearest-neighbour interpolation so that
holes (0) never blend into valid depth. Rectangles whose centre leaves the crop are dropped and counted,
as at test time. With zero rotation, zero translation and no flip the transform reproduces
:func:`~graspsr_lib.grasp.crop.evaluation_crop` pixel for pixel.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import cv2
import numpy as np

from graspsr_lib.grasp.crop import CROP_SIZE_PX, CroppedSample, CropWindow, evaluation_crop, keep_centred_inside


@dataclass(frozen=True)
class AugmentConfig:
    """How training crops are drawn.

    ``rotation_deg``: rotation uniform in ``[-rotation_deg, rotation_deg]`` degrees (180: any angle);
    ``translation_px``: integer shift of the crop centre uniform in ``[-translation_px, translation_px]`` image
    pixels per axis; ``flip``: mirror left-right with probability 1/2.
    """

    rotation_deg: float = 180.0
    translation_px: int = 40
    flip: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.rotation_deg <= 180.0:
            raise ValueError(f"rotation_deg: expected degrees in [0, 180], got {self.rotation_deg}")
        if not isinstance(self.translation_px, (int, np.integer)) or self.translation_px < 0:
            raise ValueError(f"translation_px: expected a non-negative integer of pixels, got {self.translation_px!r}")

    @classmethod
    def none(cls) -> AugmentConfig:
        """No augmentation: the evaluation crop."""
        return cls(rotation_deg=0.0, translation_px=0, flip=False)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class CropTransform:
    """An image-to-crop similarity: ``matrix`` ``(2, 3)`` maps image pixels to ``size`` x ``size`` crop
    pixels (continuous coordinates); the crop is then resized to ``output_size``.

    ``rotation_rad`` and ``flipped`` are recorded for inspection; ``matrix`` is what is applied.
    """

    matrix: np.ndarray
    size: int = CROP_SIZE_PX
    output_size: int = CROP_SIZE_PX
    rotation_rad: float = 0.0
    flipped: bool = False

    @property
    def scale(self) -> float:
        """Output pixels per crop pixel: ``output_size / size``."""
        return self.output_size / self.size

    def to_crop(self, points: np.ndarray) -> np.ndarray:
        """Image coordinates ``(..., 2)`` -> output-crop coordinates."""
        points = np.asarray(points, dtype=np.float64)
        return (points @ self.matrix[:, :2].T + self.matrix[:, 2]) * self.scale

    def to_image(self, points: np.ndarray) -> np.ndarray:
        """Output-crop coordinates ``(..., 2)`` -> image coordinates: the inverse of :meth:`to_crop`."""
        points = np.asarray(points, dtype=np.float64) / self.scale
        linear = self.matrix[:, :2]
        return (points - self.matrix[:, 2]) @ np.linalg.inv(linear).T

    def _index_matrix(self) -> np.ndarray:
        """The matrix on pixel indices (centres at integers) that ``cv2.warpAffine`` expects:
        ``i' + 1/2 = M (i + 1/2)`` gives ``i' = A i + (b + A 1/2 - 1/2)``."""
        linear, shift = self.matrix[:, :2], self.matrix[:, 2]
        return np.column_stack([linear, shift + linear @ np.full(2, 0.5) - 0.5])

    def apply(self, image: np.ndarray, *, nearest: bool = False) -> np.ndarray:
        """Warp an ``(H, W)`` or ``(H, W, C)`` image into the ``output_size`` crop (same dtype).

        Bilinear inside the crop (nearest with ``nearest=True``, for depth), reflection outside the image,
        then area resize to ``output_size`` (nearest for depth).
        """
        flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        warped = cv2.warpAffine(
            image, self._index_matrix(), (self.size, self.size), flags=flags, borderMode=cv2.BORDER_REFLECT_101
        )
        if self.output_size == self.size:
            return warped
        resize = cv2.INTER_NEAREST if nearest else cv2.INTER_AREA
        return cv2.resize(warped, (self.output_size, self.output_size), interpolation=resize)


def window_transform(window: CropWindow) -> CropTransform:
    """The axis-aligned :class:`~graspsr_lib.grasp.crop.CropWindow` as a :class:`CropTransform`."""
    matrix = np.array([[1.0, 0.0, -window.left], [0.0, 1.0, -window.top]])
    return CropTransform(matrix=matrix, size=window.size, output_size=window.output_size)


def random_transform(
    rng: np.random.Generator,
    image_shape: tuple[int, int] = (480, 640),
    *,
    size: int = CROP_SIZE_PX,
    output_size: int | None = None,
    offset_px: tuple[int, int] = (0, 0),
    config: AugmentConfig = AugmentConfig(),
) -> CropTransform:
    """A training transform drawn from ``rng`` (three draws in a fixed order: shift, angle, flip).

    The centre is that of :func:`~graspsr_lib.grasp.crop.evaluation_crop` for ``image_shape`` ``(H, W)``,
    ``size`` and ``offset_px``, plus the translation; ``output_size`` defaults to ``size``.
    """
    window = evaluation_crop(image_shape, size=size, output_size=output_size, offset_px=offset_px)
    shift = rng.integers(-config.translation_px, config.translation_px + 1, size=2)
    phi = math.radians(float(rng.uniform(-config.rotation_deg, config.rotation_deg)))
    flipped = bool(config.flip and rng.random() < 0.5)
    centre = np.array([window.left + size / 2.0, window.top + size / 2.0]) + shift
    # anticlockwise as displayed with y down: (x, y) -> (x cos + y sin, -x sin + y cos)
    rotation = np.array([[math.cos(phi), math.sin(phi)], [-math.sin(phi), math.cos(phi)]])
    linear = (np.diag([-1.0, 1.0]) if flipped else np.eye(2)) @ rotation
    matrix = np.column_stack([linear, size / 2.0 - linear @ centre])
    return CropTransform(matrix=matrix, size=size, output_size=window.output_size, rotation_rad=phi, flipped=flipped)


def transform_rectangles(corners: np.ndarray, transform: CropTransform) -> tuple[np.ndarray, int]:
    """Map ``(N, 4, 2)`` image-pixel rectangles into the crop; drop those whose centre leaves it.

    Returns the kept ``(M, 4, 2)`` output-crop rectangles (corner order kept, so ``p0 -> p1`` is still the
    opening edge) and ``N - M``.
    """
    return keep_centred_inside(transform.to_crop(np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)),
                               transform.output_size)


def augmented_sample(
    rgb: np.ndarray,
    depth: np.ndarray,
    positives: np.ndarray,
    negatives: np.ndarray,
    transform: CropTransform,
) -> CroppedSample:
    """Warp an image, its depth and its rectangles by one transform.

    The returned sample's ``window`` is the axis-aligned window of the same output size centred where the
    transform's crop is (for display only; the pixels and rectangles are those of ``transform``).
    """
    kept_pos, dropped_pos = transform_rectangles(positives, transform)
    kept_neg, dropped_neg = transform_rectangles(negatives, transform)
    centre = transform.to_image(np.full((1, 2), transform.output_size / 2.0))[0]
    window = CropWindow(
        left=int(round(centre[0] - transform.size / 2.0)),
        top=int(round(centre[1] - transform.size / 2.0)),
        size=transform.size,
        output_size=transform.output_size,
    )
    return CroppedSample(
        window=window,
        rgb=transform.apply(np.ascontiguousarray(rgb)),
        depth=transform.apply(np.ascontiguousarray(depth, dtype=np.float32), nearest=True),
        positives=kept_pos,
        negatives=kept_neg,
        positives_dropped=dropped_pos,
        negatives_dropped=dropped_neg,
    )
