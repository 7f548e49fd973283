"""The degraded x4 inputs of NTIRE 2018 tracks 2 and 3 and the same-size restorers trained on them.

* Inputs (:class:`DegradedSet`): synthetic (:func:`synthetic_track_inputs`, per-image seeds
  :func:`track_seed`, the degradation model of :mod:`graspsr_lib.sr.degradations`) or the real NTIRE 2018
  files (:func:`real_track_inputs`).
* Registration (Section 3.3.2): each input aligned to the x4 bicubic downscale of its HR image
  (:func:`register_track_inputs`, :func:`x4_target`); the border the shift fills with padding is cropped
  (:func:`registration_margin`, :func:`crop_border`).
* Denoisers (DnResNet, DnCNN; Table 3.2 and each track's ``dn_<track>``): pairs of input and x4 target,
  registered or as given (:func:`denoiser_pairs`), over several degradation draws of the same HR images
  (:func:`denoiser_draw_pairs`), optionally colour photographs only (:func:`colour_training_names`),
  trained through the module cache (:func:`train_denoiser`).
"""
from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from graspsr_lib.sr.datasets import div2k_pairs, read_image
from graspsr_lib.sr.degradations import TRACK_SETTINGS, DegradationParams, degrade_image
from graspsr_lib.sr.image_sets import Device, ImageSet, images_fingerprint, pyramid_level, recipe_fingerprint
from graspsr_lib.sr.patches import ImagePair
from graspsr_lib.sr.protocol import Rounding
from graspsr_lib.sr.registration import DEFAULT_MAX_SHIFT_PX, register
from graspsr_lib.sr.training import TrainConfig, TrainedModule, cached_module

DEGRADED_SCALE = 4
"""NTIRE 2018 tracks 2 and 3 are x4."""


DEGRADED_TRACKS: tuple[str, ...] = tuple(TRACK_SETTINGS)
"""``("mild", "difficult")``: NTIRE 2018 tracks 2 and 3."""


@dataclass(frozen=True)
class DegradedSet:
    """Degraded x4 inputs of one track, keyed like the HR images they come from.

    ``kind``: ``"synthetic"`` (made by :mod:`graspsr_lib.sr.degradations`, ``params`` per image) or
    ``"real"`` (NTIRE 2018 files, ``files`` per image). ``fingerprint`` covers names and pixels.
    """

    track: str
    kind: Literal["synthetic", "real"]
    inputs: Mapping[str, np.ndarray]
    fingerprint: str
    params: Mapping[str, DegradationParams] = field(default_factory=dict)
    files: Mapping[str, Path] = field(default_factory=dict)


def track_seed(seed: int, track: str, name: str) -> int:
    """Per-image generator seed of a synthetic track: stable across runs, machines and image order."""
    digest = hashlib.sha256(f"{seed}\0{track}\0{name}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def synthetic_track_inputs(hr_set: ImageSet, track: str, *, seed: int, shift_factor: float = 1.0) -> DegradedSet:
    """Degrade every HR image with :func:`graspsr_lib.sr.degradations.degrade_image` (seed per image).

    ``shift_factor``: misalignment range relative to the default setting (1; see
    :func:`graspsr_lib.sr.degradations.draw_params`).
    """
    if track not in DEGRADED_TRACKS:
        raise ValueError(f"unknown track {track!r}: expected one of {list(DEGRADED_TRACKS)}")
    inputs, params = {}, {}
    for name, hr in hr_set.images.items():
        inputs[name], params[name] = degrade_image(hr, track, track_seed(seed, track, name),
                                                   shift_factor=shift_factor)
    fingerprint = recipe_fingerprint(recipe="synthetic", track=track, images=images_fingerprint(inputs),
                                     params={n: p.as_dict() for n, p in params.items()})
    return DegradedSet(track, "synthetic", inputs, fingerprint, params=params)


def real_track_inputs(div2k_root: Path, split: Literal["train", "valid"], track: str,
                      names: Sequence[str]) -> DegradedSet:
    """The NTIRE 2018 track inputs (``DIV2K_<split>_LR_<track>/NNNNx4m.png``) of the DIV2K ids ``names``."""
    if track not in DEGRADED_TRACKS:
        raise ValueError(f"unknown track {track!r}: expected one of {list(DEGRADED_TRACKS)}")
    pairs = div2k_pairs(div2k_root, split, track, [int(n) for n in names])  # type: ignore[arg-type]
    inputs = {p.name: read_image(p.lr_paths[0]) for p in pairs}
    files = {p.name: p.lr_paths[0] for p in pairs}
    fingerprint = recipe_fingerprint(recipe="real", track=track, images=images_fingerprint(inputs))
    return DegradedSet(track, "real", inputs, fingerprint, files=files)


def register_track_inputs(
    degraded: DegradedSet,
    hr_set: ImageSet,
    *,
    rounding: Rounding = "per_pass",
    max_shift_px: float = DEFAULT_MAX_SHIFT_PX,
) -> dict[str, tuple[np.ndarray, tuple[float, float]]]:
    """Each degraded input aligned to the x4 bicubic downscale of its HR image (Section 3.3.2).

    Returns ``name -> (aligned uint8 (h, w, 3), (dy, dx) LR px)`` with ``aligned`` of the input's size.
    An input whose size is not the x4 size of its (modcropped) HR image is an error naming both.
    """
    check_same_names(degraded, hr_set)
    out = {}
    for name, lr in degraded.inputs.items():
        target = x4_target(degraded, hr_set, name, rounding)
        out[name] = register(lr, target, max_shift_px=max_shift_px)
    return out


def x4_target(degraded: DegradedSet, hr_set: ImageSet, name: str, rounding: Rounding = "per_pass") -> np.ndarray:
    """The x4 bicubic downscale of HR ``name``, checked against the size of its degraded input."""
    lr = degraded.inputs[name]
    target = pyramid_level(hr_set.images[name], DEGRADED_SCALE, multiple=DEGRADED_SCALE, rounding=rounding)
    if lr.shape != target.shape:
        where = degraded.files.get(name, f"{degraded.kind} {degraded.track} input {name!r}")
        raise ValueError(
            f"degraded input {where} of shape {lr.shape} does not match HR image {name!r} of shape "
            f"{hr_set.images[name].shape} at x{DEGRADED_SCALE} (expected {target.shape})"
        )
    return target


def registration_margin(shift: tuple[float, float]) -> int:
    """Border (pixels) that a shift by ``(dy, dx)`` fills with padding: ``ceil(max(|dy|, |dx|))``."""
    return int(math.ceil(max(abs(shift[0]), abs(shift[1])) - 1e-9))


def crop_border(image: np.ndarray, margin: int) -> np.ndarray:
    """``image[m:-m, m:-m]`` (the image itself for ``m == 0``)."""
    if margin == 0:
        return image
    if 2 * margin >= min(image.shape[:2]):
        raise ValueError(f"crop_border: margin {margin} leaves nothing of an image of shape {image.shape}")
    return image[margin:-margin, margin:-margin]


def denoiser_pairs(
    degraded: DegradedSet,
    hr_set: ImageSet,
    *,
    registered: bool,
    rounding: Rounding = "per_pass",
    max_shift_px: float = DEFAULT_MAX_SHIFT_PX,
) -> list[ImagePair]:
    """``(input, x4 bicubic target)`` pairs of a same-size restorer, both cropped by the registration margin.

    ``registered``: the input aligned to the target (thesis); else the degraded input as given
    ("misaligned"). Both variants crop the same border (:func:`registration_margin` of the estimated
    shift) so that they differ only in the alignment.
    """
    pairs = []
    for name, (aligned, shift) in register_track_inputs(degraded, hr_set, rounding=rounding,
                                                        max_shift_px=max_shift_px).items():
        margin = registration_margin(shift)
        source = aligned if registered else degraded.inputs[name]
        target = x4_target(degraded, hr_set, name, rounding)
        pairs.append((crop_border(source, margin), crop_border(target, margin)))
    return pairs


def denoiser_draw_pairs(
    degraded: DegradedSet,
    extra_draws: Sequence[DegradedSet],
    hr_set: ImageSet,
    *,
    registered: bool,
    held_apart: int = 0,
    rounding: Rounding = "per_pass",
    max_shift_px: float = DEFAULT_MAX_SHIFT_PX,
) -> list[ImagePair]:
    """:func:`denoiser_pairs` of several degradation draws of the same HR images, in training order.

    First the pairs of each of ``extra_draws`` without its last ``held_apart`` images (the validation
    images of :class:`graspsr_lib.sr.training.TrainConfig`, which must never be trained on), then all
    pairs of ``degraded``, so that the last ``held_apart`` pairs are the held-apart images of ``degraded``.
    Each extra draw must be of ``degraded``'s track and kind and hold some of its image names in the same
    order (a draw of the colour photographs only, say).
    """
    names = list(degraded.inputs)
    if not 0 <= held_apart <= len(names):
        raise ValueError(f"held_apart must be in [0, {len(names)}] (the images of the draw), got {held_apart!r}")
    held = set(names[len(names) - held_apart:])
    pairs: list[ImagePair] = []
    for i, draw in enumerate(extra_draws):
        drawn = list(draw.inputs)
        if (draw.track, draw.kind) != (degraded.track, degraded.kind) or drawn != [n for n in names if n in drawn]:
            raise ValueError(
                f"extra degradation draw {i} ({draw.kind} {draw.track}, images {drawn}) does not match "
                f"the draw it extends ({degraded.kind} {degraded.track}, images {names}): it must hold some of "
                "those images in the same order")
        kept = subset(draw, [n for n in drawn if n not in held])
        pairs += denoiser_pairs(kept, ImageSet({n: hr_set.images[n] for n in kept.inputs},
                                               hr_set.fingerprint),
                                registered=registered, rounding=rounding, max_shift_px=max_shift_px)
    return pairs + denoiser_pairs(degraded, hr_set, registered=registered, rounding=rounding,
                                  max_shift_px=max_shift_px)


def train_denoiser(
    train_config: TrainConfig,
    degraded: DegradedSet,
    hr_set: ImageSet,
    *,
    registered: bool,
    rounding: Rounding = "per_pass",
    max_shift_px: float = DEFAULT_MAX_SHIFT_PX,
    extra_draws: Sequence[DegradedSet] = (),
    colour_only: bool = False,
    cache_root: Path | None = None,
    progress: bool = True,
    device: Device = "cpu",
) -> TrainedModule:
    """A same-size restorer (DnResNet, DnCNN) trained on :func:`denoiser_pairs` of ``degraded``, and of
    each of ``extra_draws`` (further degradation draws of the same HR images) through
    :func:`denoiser_draw_pairs`; the held-apart validation images (the last
    ``train_config.validation_images``) are scored on ``degraded`` only and never trained on.

    ``colour_only``: grey HR images (:func:`is_grey`) are left out of the training pairs (the held-apart
    images stay). A restorer of RGB inputs that sees grey targets learns that the three channels are
    equal and averages them: on colour photographs its outputs lose saturation.
    """
    held = train_config.validation_images
    parts: dict[str, Any] = {}
    if extra_draws:
        parts = {"extra_draws": [d.fingerprint for d in extra_draws], "held_apart": held}
    if colour_only:
        parts.update(colour_only=True, held_apart=held)
    data = recipe_fingerprint(recipe="denoiser", degraded=degraded.fingerprint, hr=hr_set.fingerprint,
                              registered=registered, rounding=rounding, max_shift_px=max_shift_px, **parts)

    def build() -> list[ImagePair]:
        draws, images = [degraded, *extra_draws], hr_set
        if colour_only:
            names = colour_training_names(hr_set, held_apart=held)
            draws = [subset(d, [n for n in names if n in d.inputs or d is degraded]) for d in draws]
            images = ImageSet.from_images({n: hr_set.images[n] for n in names})
        return denoiser_draw_pairs(draws[0], draws[1:], images, registered=registered, held_apart=held,
                                   rounding=rounding, max_shift_px=max_shift_px)

    return cached_module(train_config, build, data, cache_root=cache_root, progress=progress, device=device)


def is_grey(image: np.ndarray) -> bool:
    """True when the three channels of ``image`` (``(H, W, 3)``) are equal everywhere."""
    return bool(np.array_equal(image[..., 0], image[..., 1]) and np.array_equal(image[..., 1], image[..., 2]))


def colour_training_names(hr_set: ImageSet, *, held_apart: int) -> list[str]:
    """The names of ``hr_set`` in order without its grey images, except the last ``held_apart`` (the
    validation images), which are always kept; an error when no colour training image remains."""
    names = hr_set.names
    if not 0 <= held_apart < len(names):
        raise ValueError(f"held_apart must be in [0, {len(names) - 1}] for {len(names)} images, got {held_apart!r}")
    training, held = names[:len(names) - held_apart], names[len(names) - held_apart:]
    colour = [n for n in training if not is_grey(hr_set.images[n])]
    if not colour:
        raise ValueError(f"colour_only: every training image is grey ({training}); a colour restorer needs at least "
                         "one colour photograph (or set colour_only to False)")
    return colour + held


def subset(degraded: DegradedSet, names: Sequence[str]) -> DegradedSet:
    """``degraded`` restricted to ``names`` (in that order), its parameters and files with it."""
    missing = [n for n in names if n not in degraded.inputs]
    if missing:
        raise KeyError(f"{degraded.kind} {degraded.track} inputs hold no image {missing}; have {list(degraded.inputs)}")
    inputs = {n: degraded.inputs[n] for n in names}
    return DegradedSet(degraded.track, degraded.kind, inputs,
                       recipe_fingerprint(recipe="subset", of=degraded.fingerprint, names=list(names)),
                       params={n: degraded.params[n] for n in names if n in degraded.params},
                       files={n: degraded.files[n] for n in names if n in degraded.files})


def check_same_names(degraded: DegradedSet, hr_set: ImageSet) -> None:
    """Raise ``ValueError`` unless ``degraded`` holds an input for exactly the HR images of ``hr_set``."""
    if set(degraded.inputs) != set(hr_set.images):
        raise ValueError(
            f"{degraded.track} inputs {sorted(degraded.inputs)} do not match the HR images {sorted(hr_set.images)}"
        )
