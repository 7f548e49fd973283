"""Named HR image sets and the data fingerprints of the SR recipes: the bottom layer of the EMBSR modules.

* :class:`ImageSet`: uint8 RGB images by name, with a fingerprint of names and pixels
  (:func:`images_fingerprint`).
* :func:`recipe_fingerprint`: the data fingerprint of a module's training pairs: the recipe's parts and
  the code fingerprint of :data:`RECIPE_ENTRY` (so a change of how pairs are made changes the keys).
* :func:`pyramid_level`: the MATLAB-bicubic pyramid level of an HR image (modcropped first, as the
  benchmarks do); :func:`bicubic_upscale`: MATLAB bicubic upscaling rounded to 8 bit.
"""
from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from graspsr_lib.common.fingerprint import code_fingerprint
from graspsr_lib.sr.metrics import quantize_8bit
from graspsr_lib.sr.protocol import Rounding, bicubic_downscale, modcrop
from graspsr_lib.sr.resize import imresize

Device = str | torch.device

RECIPE_ENTRY = "graspsr_lib.sr.embsr"
"""The module (the top of the SR recipes: its import closure holds this module and
:mod:`graspsr_lib.sr.tracks`) whose code fingerprint (its import closure: pyramid, degradations, registration, tiling, the
producers' training) enters every data fingerprint made here, so that a change of how pairs are made
changes the keys of the modules trained on them (no hand-bumped version)."""


@dataclass(frozen=True)
class ImageSet:
    """Named uint8 RGB images ``(H, W, 3)`` and a fingerprint of their names and pixels."""

    images: Mapping[str, np.ndarray]
    fingerprint: str

    @classmethod
    def from_images(cls, images: Mapping[str, np.ndarray]) -> ImageSet:
        """Check every image is uint8 ``(H, W, 3)`` and fingerprint the set (:func:`images_fingerprint`)."""
        for name, image in images.items():
            check_rgb(image, f"image {name!r}")
        return cls(dict(images), images_fingerprint(images))

    @property
    def names(self) -> list[str]:
        return list(self.images)


def images_fingerprint(images: Mapping[str, np.ndarray]) -> str:
    """Hex sha256 over the sorted names and each image's dtype, shape and bytes."""
    digest = hashlib.sha256()
    for name in sorted(images):
        array = np.ascontiguousarray(images[name])
        digest.update(f"{name}\0{array.dtype.str}{array.shape}\0".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def recipe_fingerprint(**parts: Any) -> str:
    """Hex sha256 of the canonical JSON of ``parts`` and the code fingerprint of :data:`RECIPE_ENTRY`:
    a data fingerprint (``parts`` name the recipe and the fingerprints of its inputs)."""
    payload = {"code": code_fingerprint([RECIPE_ENTRY]), **parts}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def pyramid_level(hr: np.ndarray, scale: int, *, multiple: int, rounding: Rounding = "per_pass") -> np.ndarray:
    """``modcrop(hr, multiple)`` MATLAB-bicubic-downscaled by ``scale`` (``scale == 1``: the crop itself).

    ``hr``: uint8 ``(H, W, 3)``; ``multiple`` must be a multiple of ``scale``. Returns uint8
    ``(H' / scale, W' / scale, 3)`` with ``H' = H - H mod multiple``.
    """
    if multiple % scale:
        raise ValueError(f"pyramid_level: multiple {multiple} is not a multiple of the scale {scale}")
    cropped = modcrop(hr, multiple)
    if cropped.shape[0] == 0 or cropped.shape[1] == 0:
        raise ValueError(f"pyramid_level: image of shape {hr.shape} is smaller than {multiple} x {multiple}")
    return cropped if scale == 1 else bicubic_downscale(cropped, scale, rounding=rounding)


def bicubic_upscale(lr: np.ndarray, scale: int) -> np.ndarray:
    """MATLAB-bicubic ``lr`` x ``scale`` in float, rounded to 8 bit."""
    return quantize_8bit(imresize(lr, scale))


def check_rgb(image: np.ndarray, what: str) -> None:
    """Raise ``ValueError`` naming ``what`` unless ``image`` is a uint8 RGB array ``(H, W, 3)``."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"{what}: expected a uint8 RGB image (H, W, 3), got "
                         f"{getattr(image, 'dtype', type(image).__name__)} {getattr(image, 'shape', '')}")
