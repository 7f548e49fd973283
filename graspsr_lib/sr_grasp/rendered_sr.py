"""SR modules trained on rendered Cornell-format scenes: the training objects only, never a test image.

The training images are the 360x360 evaluation crops (the detector's view) of the **training and validation
parts** of the rendered split whose test fold the table is scored on; the validation images go last, where
:attr:`graspsr_lib.sr.training.TrainConfig.validation_images` holds them apart to measure convergence.
:func:`rendered_hr_set` refuses an image id or an object shared with the test part. The networks and the
schedule are 04's (:mod:`.photo_sr`), with this notebook's iterations; the modules are cached under the
SR module cache's keys (data fingerprint of the crops' pixels), so a rerun reuses them.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from graspsr_lib.grasp.crop import CROP_SIZE_PX, evaluation_crop
from graspsr_lib.grasp.training import LoadedImage
from graspsr_lib.sr import experiments as sx
from graspsr_lib.sr.embsr import ImageSet, pyramid_pairs, step_fingerprint, train_pyramid_modules
from graspsr_lib.sr.training import TrainedModule, cached_module


class TestImageInTraining(ValueError):
    """A test image (or an image of a test object) was about to be used for training."""


def check_no_test_images(train: Sequence[LoadedImage], test: Sequence[LoadedImage]) -> None:
    """Raise :class:`TestImageInTraining` naming the image ids or object ids ``train`` shares with ``test``."""
    shared_images = sorted({i.image_id for i in train} & {i.image_id for i in test})
    shared_objects = sorted({i.object_id for i in train} & {i.object_id for i in test})
    if shared_images or shared_objects:
        raise TestImageInTraining(f"SR training on rendered scenes: image ids {shared_images} and object ids "
                                  f"{shared_objects} are also in the test part; expected none (train on training "
                                  "objects only)")


def crop_360(image: LoadedImage) -> Any:
    """The label-free 360x360 evaluation crop of one image, uint8 ``(360, 360, 3)``."""
    return evaluation_crop(image.rgb.shape[:2], size=CROP_SIZE_PX).apply(image.rgb)


def rendered_hr_set(train: Sequence[LoadedImage], validation: Sequence[LoadedImage],
                    test: Sequence[LoadedImage]) -> ImageSet:
    """The HR training set: the 360 crops of ``train`` then ``validation`` (held apart, last), named
    ``rendered_<image id>``; checked against ``test`` (:func:`check_no_test_images`)."""
    check_no_test_images([*train, *validation], test)
    if not train:
        raise ValueError("rendered_hr_set: no training image")
    return ImageSet.from_images({f"rendered_{i.image_id}": crop_360(i) for i in [*train, *validation]})


def rendered_settings(settings: sx.SRSettings, *, iterations: int, n_validation: int) -> sx.SRSettings:
    """04's ``settings`` with ``iterations`` per module and ``n_validation`` held-apart images (keep-best only
    with validation)."""
    return dataclasses.replace(settings, iterations=iterations, validation_images=n_validation,
                               validate_every=max(1, min(settings.validate_every, iterations // 4 or 1)),
                               keep_best=settings.keep_best and n_validation > 0)


def rendered_modules(hr_set: ImageSet, settings: sx.SRSettings, cache_root: Path, *, device: str = "cpu",
                     progress: bool = True) -> dict[str, TrainedModule]:
    """EDSR x2 and x4 and the EDSR-PP modules ``sr2to1``, ``sr4to2`` trained on ``hr_set`` (cached)."""
    common: dict[str, Any] = {"cache_root": cache_root, "progress": progress, "device": device}
    modules: dict[str, TrainedModule] = {}
    for scale in (2, 4):
        config = settings.train_config("edsr", scale=scale, iterations=settings.iterations)

        def edsr_pairs(scale: int = scale, patch: int = config.patch) -> list:
            return pyramid_pairs(hr_set, scale, patch=patch, rounding=settings.rounding, pre_upsample=False)

        fingerprint = step_fingerprint(hr_set, (scale, 1), multiple=scale, rounding=settings.rounding)
        modules[f"edsr_x{scale}"] = cached_module(config, edsr_pairs, fingerprint, **common)
    modules.update(train_pyramid_modules(hr_set, settings.embsr_config(), ("sr2to1", "sr4to2"), **common))
    return modules
