"""EMBSR, the efficient module based SR network of thesis Section 3.2.1 and Fig 3.1.

Modules (each one network, trained by :mod:`graspsr_lib.sr.training` and cached by its key, whose data
fingerprint (:func:`recipe_fingerprint`) names how its pairs are made here and the code that makes them):

* **Track 1 (x8 bicubic)**: three x2 SR modules (EDSR-PP by default), each trained for its own step of
  the bicubic pyramid of the HR image, ``x8 -> x4`` (``sr8to4``), ``x4 -> x2`` (``sr4to2``) and
  ``x2 -> x1`` (``sr2to1``). Inputs and targets are MATLAB-bicubic downscales of the same HR crop
  (:func:`pyramid_level`).
* **Recycled pyramid** (``EMBSRConfig.recycle_pyramid``, the CPU profiles; off in the thesis, which trains
  each of the three for 300 epochs): only ``sr2to1`` is a long training; ``sr4to2`` starts from its weights
  and is fine-tuned on its own step's pairs (``fine_tune_iterations`` at ``fine_tune_lr``), then ``sr8to4``
  from ``sr4to2``'s (:func:`train_pyramid_modules`). On a few photographs the coarse levels hold a quarter
  and a sixteenth of the finest level's pixels, and a module trained on them alone learns less than the
  finest module does (measured on the held-apart images: issue 14's closing note).
* **Sequential re-training** (``EMBSRConfig.sequential_retraining``): ``sr4to2`` is fine-tuned on the
  (self-ensembled) outputs of ``sr8to4`` on the x8 inputs (``sr4to2_seq``), then ``sr2to1`` on the
  outputs of ``sr8to4`` and ``sr4to2_seq`` (``sr2to1_seq``).
* **Tracks 2 and 3 (degraded x4)**: a denoising/deblurring module (DnResNet) per track trained on
  degraded x4 inputs REGISTERED to the x4 bicubic downscale of HR (``dn_<track>``), followed by the
  second and third track-1 modules recycled: ``sr4to2`` fine-tuned on the outputs of ``dn_<track>``
  (``sr4to2_<track>``), then ``sr2to1`` fine-tuned on the outputs of ``dn_<track>`` and
  ``sr4to2_<track>`` (``sr2to1_<track>``). Five long trainings (three SR modules, two denoisers) and
  four recycled modules, as Fig 3.1 (with ``recycle_pyramid``: three long trainings and six recycled).

The inputs of tracks 2 and 3 (synthetic or real, registered) and the denoisers' pairs and training live
in :mod:`graspsr_lib.sr.tracks`, the image sets, data fingerprints and pyramid levels in
:mod:`graspsr_lib.sr.image_sets`; both are re-exported here.

Chains (:func:`embsr_chain`): EMBSR x8 = ``sr8to4, sr4to2(_seq), sr2to1(_seq)``; EMBSR x4 =
``sr4to2, sr2to1``; EMBSR x2 = ``sr2to1``; track ``t`` = ``dn_t, sr4to2_t, sr2to1_t``. Each module runs
tiled (:func:`graspsr_lib.sr.tiling.upscale_image`) with the geometric self-ensemble of its own input
when ``self_ensemble``; its output is clipped and rounded to 8 bit before the next module, as the
authors' pipeline passed saved images between modules, and as the re-training pairs are stored.

Size rule: images whose sides are not multiples of the chain's total scale are cropped to the largest
multiple, keeping the top-left corner (:func:`graspsr_lib.sr.protocol.modcrop`, as the benchmarks do):
a multiple of 8 for every track-1 training pair (so that all levels of the pyramid are exact
downscales of one crop), of 4 for tracks 2 and 3. Training images whose module input is smaller than
the training patch are left out of that module's pairs (:func:`step_pairs` reports them).
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from graspsr_lib.sr.image_sets import (  # noqa: F401  (re-exported: the EMBSR data layer)
    RECIPE_ENTRY,
    Device,
    ImageSet,
    bicubic_upscale,
    check_rgb,
    images_fingerprint,
    pyramid_level,
    recipe_fingerprint,
)
from graspsr_lib.sr.patches import ImagePair
from graspsr_lib.sr.protocol import Rounding
from graspsr_lib.sr.registration import DEFAULT_MAX_SHIFT_PX
from graspsr_lib.sr.tiling import upscale_image
from graspsr_lib.sr.tracks import (  # noqa: F401  (re-exported: tracks 2 and 3)
    DEGRADED_SCALE,
    DEGRADED_TRACKS,
    DegradedSet,
    check_same_names,
    crop_border,
    denoiser_draw_pairs,
    denoiser_pairs,
    real_track_inputs,
    register_track_inputs,
    registration_margin,
    synthetic_track_inputs,
    track_seed,
    train_denoiser,
    x4_target,
)
from graspsr_lib.sr.training import TrainConfig, TrainedModule, cached_module, fine_tune

TRACK1_STEPS: dict[str, tuple[int, int]] = {"sr8to4": (8, 4), "sr4to2": (4, 2), "sr2to1": (2, 1)}
"""Track-1 module name -> (input scale, output scale) relative to HR."""

TRACK1_MULTIPLE = 8
"""Track-1 training HR images are cropped to a multiple of this (the x8 chain's total scale)."""

@dataclass(frozen=True)
class EMBSRConfig:
    """How the EMBSR modules are trained and run.

    ``sr_module``: the training of each x2 SR module (``scale`` 2; EDSR-PP in the thesis);
    ``denoiser``: the training of each track's denoiser (``scale`` 1; DnResNet in the thesis).
    ``fine_tune_iterations`` / ``fine_tune_lr``: the short re-training of recycled and sequentially
    re-trained modules (thesis: 100 epochs at 1e-5). ``rounding``: how the bicubic pyramid is rounded
    (:func:`graspsr_lib.sr.protocol.bicubic_downscale`). ``tile`` / ``overlap``: LR pixels of the tiled
    inference, also used to make the re-training inputs. ``max_shift_px``: bound of the registration
    search, in x4 LR pixels. ``recycle_pyramid``: ``sr4to2`` and ``sr8to4`` are recycled from the next finer
    module instead of trained long (:func:`train_pyramid_modules`).
    """

    sr_module: TrainConfig
    denoiser: TrainConfig
    fine_tune_iterations: int
    fine_tune_lr: float
    sequential_retraining: bool = True
    self_ensemble: bool = True
    rounding: Rounding = "per_pass"
    tile: int = 256
    overlap: int = 16
    max_shift_px: float = DEFAULT_MAX_SHIFT_PX
    recycle_pyramid: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.recycle_pyramid, bool):
            raise ValueError(f"recycle_pyramid must be a bool, got {self.recycle_pyramid!r}")
        if self.sr_module.scale != 2:
            raise ValueError(f"EMBSRConfig.sr_module must train x2 modules, got scale {self.sr_module.scale}")
        if self.denoiser.scale != 1:
            raise ValueError(f"EMBSRConfig.denoiser must keep the size (scale 1), got scale {self.denoiser.scale}")
        if isinstance(self.fine_tune_iterations, bool) or not isinstance(self.fine_tune_iterations, int) \
                or self.fine_tune_iterations < 1:
            raise ValueError(f"fine_tune_iterations must be a positive integer, got {self.fine_tune_iterations!r}")
        if not self.fine_tune_lr > 0:
            raise ValueError(f"fine_tune_lr must be positive, got {self.fine_tune_lr!r}")

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready record of the whole configuration."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        values["sr_module"] = self.sr_module.as_dict()
        values["denoiser"] = self.denoiser.as_dict()
        return values


@dataclass(frozen=True)
class Chain:
    """Trained modules applied one after another: ``modules`` are ``(name, module)`` in order."""

    name: str
    modules: tuple[tuple[str, TrainedModule], ...]
    self_ensemble: bool

    @property
    def scale(self) -> int:
        """Product of the modules' scales (8 for the x8 chain, 4 for tracks 2 and 3)."""
        return math.prod(module.config.scale for _, module in self.modules)

    @property
    def module_names(self) -> list[str]:
        return [name for name, _ in self.modules]


def pyramid_pairs(hr_set: ImageSet, scale: int, *, patch: int, rounding: Rounding, pre_upsample: bool
                  ) -> list[ImagePair]:
    """Pairs of a single network at ``scale``: ``(bicubic LR, HR)`` or, pre-upsampled (SRCNN, VDSR),
    ``(bicubic LR upscaled back by bicubic, HR)``; HR cropped to a multiple of ``scale``."""
    lr_patch = max(1, math.ceil(patch / scale)) if pre_upsample else patch
    pairs = step_pairs(hr_set, (scale, 1), patch=lr_patch, multiple=scale, rounding=rounding)[0]
    if not pre_upsample:
        return pairs
    return [(bicubic_upscale(lr, scale), hr) for lr, hr in pairs]


def step_pairs(
    hr_set: ImageSet,
    step: tuple[int, int],
    *,
    patch: int,
    multiple: int = TRACK1_MULTIPLE,
    rounding: Rounding = "per_pass",
) -> tuple[list[ImagePair], list[str], list[str]]:
    """Training pairs of one pyramid step ``(in_scale, out_scale)``, e.g. ``(8, 4)``.

    Returns ``(pairs, used, skipped)``: ``(pyramid_level(hr, in), pyramid_level(hr, out))`` per HR image
    whose input holds a ``patch x patch`` patch, the names used and the names left out.
    """
    in_scale, out_scale = step
    pairs, used, skipped = [], [], []
    for name, hr in hr_set.images.items():
        lr = pyramid_level(hr, in_scale, multiple=multiple, rounding=rounding)
        if min(lr.shape[:2]) < patch:
            skipped.append(name)
            continue
        pairs.append((lr, pyramid_level(hr, out_scale, multiple=multiple, rounding=rounding)))
        used.append(name)
    if not pairs:
        raise ValueError(
            f"step x{in_scale} -> x{out_scale}: no training image is large enough for an LR patch of {patch} px "
            f"(images {sorted(hr_set.images)}, cropped to a multiple of {multiple})"
        )
    return pairs, used, skipped


def step_fingerprint(hr_set: ImageSet, step: tuple[int, int], *, multiple: int, rounding: Rounding) -> str:
    """Data fingerprint of :func:`step_pairs` (computed without building the pairs)."""
    return recipe_fingerprint(recipe="pyramid", hr=hr_set.fingerprint, step=list(step), multiple=multiple,
                              rounding=rounding)


def run_module(
    module: TrainedModule,
    image: np.ndarray,
    *,
    self_ensemble: bool,
    tile: int,
    overlap: int,
    device: Device | None = None,
) -> np.ndarray:
    """One module on uint8 ``image (h, w, 3)``, tiled: uint8 ``(s h, s w, 3)``, ``s = module.config.scale``."""
    return upscale_image(module.model, image, scale=module.config.scale, tile=tile, overlap=overlap,
                         self_ensemble=self_ensemble, device=device)


def run_chain(
    chain: Chain, image: np.ndarray, *, tile: int, overlap: int, device: Device | None = None
) -> np.ndarray:
    """``chain`` on uint8 ``image (h, w, 3)``: uint8 ``(S h, S w, 3)``, ``S = chain.scale``.

    Each module's output is rounded to 8 bit before the next module (module docstring).
    """
    check_rgb(image, f"{chain.name} input")
    out = image
    for _, module in chain.modules:
        out = run_module(module, out, self_ensemble=chain.self_ensemble, tile=tile, overlap=overlap, device=device)
    return out


def chained_pairs(
    producers: Sequence[TrainedModule],
    inputs: Mapping[str, np.ndarray],
    targets: Mapping[str, np.ndarray],
    *,
    self_ensemble: bool,
    tile: int,
    overlap: int,
    scale: int = 2,
    device: Device | None = None,
) -> list[ImagePair]:
    """Re-training pairs: ``(producers applied in order to inputs[name], targets[name])`` per name.

    The producers run as in a chain (:func:`run_chain`, 8-bit between modules, self-ensemble when
    asked). Each target must be ``scale`` times the produced image; a mismatch names the image.
    """
    missing = sorted(set(inputs) - set(targets))
    if missing:
        raise ValueError(f"chained_pairs: no targets for inputs {missing}")
    chain = Chain("producers", tuple((f"producer {i}", m) for i, m in enumerate(producers)), self_ensemble)
    pairs = []
    for name, image in inputs.items():
        produced = run_chain(chain, image, tile=tile, overlap=overlap, device=device)
        target = targets[name]
        if target.shape[:2] != (scale * produced.shape[0], scale * produced.shape[1]):
            raise ValueError(
                f"chained_pairs: image {name!r}: produced input {produced.shape} and target {target.shape} "
                f"are not in ratio x{scale}"
            )
        pairs.append((produced, target))
    return pairs


def chained_fingerprint(
    producers: Sequence[TrainedModule], inputs_fingerprint: str, targets_recipe: Mapping[str, Any], config: EMBSRConfig
) -> str:
    """Data fingerprint of :func:`chained_pairs` from the producers, the inputs and how targets are made."""
    return recipe_fingerprint(recipe="chained", producers=[m.fingerprint for m in producers],
                              inputs=inputs_fingerprint, targets=dict(targets_recipe),
                              self_ensemble=config.self_ensemble, tile=config.tile, overlap=config.overlap)


def train_track1(
    hr_set: ImageSet,
    config: EMBSRConfig,
    *,
    cache_root: Path | None = None,
    progress: bool = True,
    device: Device = "cpu",
) -> dict[str, TrainedModule]:
    """The track-1 modules, trained or loaded from the cache.

    Keys: ``sr8to4``, ``sr4to2``, ``sr2to1`` (:func:`train_pyramid_modules`), then with
    ``config.sequential_retraining`` ``sr4to2_seq`` and ``sr2to1_seq`` (module docstring).
    """
    modules = train_pyramid_modules(hr_set, config, tuple(TRACK1_STEPS), cache_root=cache_root, progress=progress,
                                    device=device)
    patch = config.sr_module.patch
    if not config.sequential_retraining:
        return modules

    def x8() -> dict[str, np.ndarray]:
        return _levels(hr_set, 8, TRACK1_MULTIPLE, config.rounding, patch)

    x8_recipe = {"pyramid": 8, "multiple": TRACK1_MULTIPLE, "rounding": config.rounding, "hr": hr_set.fingerprint}
    x8_fp = recipe_fingerprint(**x8_recipe, patch=patch)
    producers = [modules["sr8to4"]]
    for name, parent, out_scale in (("sr4to2_seq", "sr4to2", 2), ("sr2to1_seq", "sr2to1", 1)):
        targets_recipe = {"pyramid": out_scale, "multiple": TRACK1_MULTIPLE, "rounding": config.rounding}
        modules[name] = _fine_tuned(modules[parent], producers, x8, x8_fp, hr_set, out_scale, TRACK1_MULTIPLE,
                                    targets_recipe, config, cache_root, progress, device)
        producers = producers + [modules[name]]
    return modules


PYRAMID_ORDER: tuple[str, ...] = ("sr2to1", "sr4to2", "sr8to4")
"""The pyramid modules finest first: under ``recycle_pyramid`` each starts from the one before it."""


def train_pyramid_modules(
    hr_set: ImageSet,
    config: EMBSRConfig,
    names: Sequence[str] = tuple(TRACK1_STEPS),
    *,
    cache_root: Path | None = None,
    progress: bool = True,
    device: Device = "cpu",
) -> dict[str, TrainedModule]:
    """The x2 SR modules ``names`` (keys of :data:`TRACK1_STEPS`) of the bicubic pyramid of ``hr_set``,
    trained or loaded from the cache, keyed and ordered as ``names``.

    Each module learns its own step's pairs (:func:`step_pairs`). Without ``config.recycle_pyramid``
    each is a long training (``config.sr_module``; the thesis). With it, only ``sr2to1`` is; ``sr4to2``
    is ``sr2to1`` fine-tuned on the x4 -> x2 pairs and ``sr8to4`` is ``sr4to2`` fine-tuned on the
    x8 -> x4 pairs (:func:`graspsr_lib.sr.training.fine_tune`, ``fine_tune_iterations`` at
    ``fine_tune_lr``, constant rate), so a coarse module needs the finer ones (trained too, not returned).
    """
    unknown = [n for n in names if n not in TRACK1_STEPS]
    if unknown:
        raise ValueError(f"train_pyramid_modules: unknown modules {unknown}; expected names from {list(TRACK1_STEPS)}")
    patch = config.sr_module.patch
    # recycled, a coarse module needs every finer one (each starts the next); long-trained, only those asked for
    needed = PYRAMID_ORDER[: max(PYRAMID_ORDER.index(n) for n in names) + 1] if names else ()
    trained: dict[str, TrainedModule] = {}
    finer: TrainedModule | None = None
    for name in needed:
        if not config.recycle_pyramid and name not in names:
            continue
        step = TRACK1_STEPS[name]

        def build(step: tuple[int, int] = step) -> list[ImagePair]:
            return step_pairs(hr_set, step, patch=patch, multiple=TRACK1_MULTIPLE, rounding=config.rounding)[0]

        data = step_fingerprint(hr_set, step, multiple=TRACK1_MULTIPLE, rounding=config.rounding)
        if config.recycle_pyramid and finer is not None:
            module = fine_tune(finer, build, data, lr=config.fine_tune_lr, iterations=config.fine_tune_iterations,
                               cache_root=cache_root, progress=progress, device=device)
        else:
            module = cached_module(config.sr_module, build, data, cache_root=cache_root, progress=progress,
                                   device=device)
        trained[name] = finer = module
    return {name: trained[name] for name in names}


def track1_role(name: str, module: TrainedModule) -> str:
    """How the track-1 module ``name`` was made, for tables and learning-curve panels: a long training, a
    recycled pyramid module (fine-tuned from the next finer one) or a sequential re-training."""
    if name.endswith("_seq"):
        return "EMBSR sequential re-training, x2 modules"
    if module.parent_fingerprint:
        return "EMBSR recycled pyramid modules (fine-tuned from the finer), x2"
    return "EMBSR long training, x2 modules"


def train_track(
    degraded: DegradedSet,
    hr_set: ImageSet,
    track1: Mapping[str, TrainedModule],
    config: EMBSRConfig,
    *,
    denoiser_draws: Sequence[DegradedSet] = (),
    denoiser_colour_only: bool = False,
    cache_root: Path | None = None,
    progress: bool = True,
    device: Device = "cpu",
) -> dict[str, TrainedModule]:
    """Track 2 or 3 modules: ``dn_<track>`` (long), ``sr4to2_<track>``, ``sr2to1_<track>`` (recycled).

    ``denoiser_draws``: further degradation draws of the training images that ``dn_<track>`` also trains
    on (:func:`train_denoiser`'s ``extra_draws``), on the colour photographs alone with
    ``denoiser_colour_only`` (its ``colour_only``); the recycled modules train on ``degraded`` alone, all images.

    ``track1`` must hold ``sr4to2`` and ``sr2to1`` (from :func:`train_track1`); they are the parents.
    The recycled modules are fine-tuned on the outputs of the preceding modules applied to the
    registered training inputs, against the x2 bicubic downscale of HR and HR itself.
    """
    track = degraded.track
    check_same_names(degraded, hr_set)
    dn = train_denoiser(config.denoiser, degraded, hr_set, registered=True, rounding=config.rounding,
                        max_shift_px=config.max_shift_px, extra_draws=denoiser_draws,
                        colour_only=denoiser_colour_only, cache_root=cache_root,
                        progress=progress, device=device)
    modules = {f"dn_{track}": dn}
    def aligned() -> dict[str, np.ndarray]:
        registered = register_track_inputs(degraded, hr_set, rounding=config.rounding,
                                           max_shift_px=config.max_shift_px)
        return {name: pair[0] for name, pair in registered.items()}

    aligned_fp = recipe_fingerprint(recipe="registered", degraded=degraded.fingerprint, hr=hr_set.fingerprint,
                                    rounding=config.rounding, max_shift_px=config.max_shift_px)
    producers = [dn]
    for name, parent, out_scale in ((f"sr4to2_{track}", "sr4to2", 2), (f"sr2to1_{track}", "sr2to1", 1)):
        targets_recipe = {"pyramid": out_scale, "multiple": DEGRADED_SCALE, "rounding": config.rounding}
        modules[name] = _fine_tuned(track1[parent], producers, aligned, aligned_fp, hr_set, out_scale,
                                    DEGRADED_SCALE, targets_recipe, config, cache_root, progress, device)
        producers = producers + [modules[name]]
    return modules


def embsr_chain(modules: Mapping[str, TrainedModule], scale_or_track: int | str, *, self_ensemble: bool = True,
                sequential_retraining: bool = True) -> Chain:
    """EMBSR chain of Fig 3.1 from trained ``modules`` (as returned by :func:`train_track1` /
    :func:`train_track`): ``8``, ``4``, ``2`` (bicubic inputs) or ``"mild"`` / ``"difficult"`` (x4)."""
    seq = "_seq" if sequential_retraining else ""
    names: dict[int | str, list[str]] = {
        8: ["sr8to4", f"sr4to2{seq}", f"sr2to1{seq}"],
        4: ["sr4to2", "sr2to1"],
        2: ["sr2to1"],
        **{t: [f"dn_{t}", f"sr4to2_{t}", f"sr2to1_{t}"] for t in DEGRADED_TRACKS},
    }
    if scale_or_track not in names:
        raise ValueError(f"EMBSR chains exist for {sorted(names, key=str)}, got {scale_or_track!r}")
    wanted = names[scale_or_track]
    missing = [n for n in wanted if n not in modules]
    if missing:
        raise KeyError(f"EMBSR {scale_or_track} needs modules {missing}, which were not trained; have {sorted(modules)}")
    label = f"EMBSR x{scale_or_track}" if isinstance(scale_or_track, int) else f"EMBSR {scale_or_track}"
    return Chain(label, tuple((n, modules[n]) for n in wanted), self_ensemble)


def _fine_tuned(
    parent: TrainedModule,
    producers: Sequence[TrainedModule],
    inputs: Callable[[], Mapping[str, np.ndarray]],
    inputs_fp: str,
    hr_set: ImageSet,
    out_scale: int,
    multiple: int,
    targets_recipe: Mapping[str, Any],
    config: EMBSRConfig,
    cache_root: Path | None,
    progress: bool,
    device: Device,
) -> TrainedModule:
    """``parent`` fine-tuned on the outputs of ``producers`` on ``inputs()`` against pyramid level ``out_scale``.

    ``inputs`` is called only when the module has to be trained (``inputs_fp`` identifies them).
    """
    data = chained_fingerprint(producers, inputs_fp, {**targets_recipe, "hr": hr_set.fingerprint}, config)

    def build() -> list[ImagePair]:
        images = inputs()
        targets = {n: pyramid_level(hr_set.images[n], out_scale, multiple=multiple, rounding=config.rounding)
                   for n in images}
        pairs = chained_pairs(producers, images, targets, self_ensemble=config.self_ensemble, tile=config.tile,
                              overlap=config.overlap, device=device)
        return [p for p in pairs if min(p[0].shape[:2]) >= config.sr_module.patch]

    return fine_tune(parent, build, data, lr=config.fine_tune_lr, iterations=config.fine_tune_iterations,
                     cache_root=cache_root, progress=progress, device=device)


def _levels(hr_set: ImageSet, scale: int, multiple: int, rounding: Rounding, patch: int) -> dict[str, np.ndarray]:
    """Pyramid level ``scale`` of every HR image whose level holds a training patch."""
    levels = {n: pyramid_level(hr, scale, multiple=multiple, rounding=rounding) for n, hr in hr_set.images.items()}
    return {n: level for n, level in levels.items() if min(level.shape[:2]) >= patch}

