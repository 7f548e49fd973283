"""The detectors of the table: 03's Ours(360) and a detector trained directly at the camera's resolution.

* **Rendered test fold**: Ours(360) of 03's object-wise cross-validation, fold ``fold`` (the same spec,
  training config, split and cache key as 03's, :func:`fold_detector`); its test fold is never seen by it or
  by the rendered-trained SR modules.
* **Real reference images**: 03's transfer Ours(360) (trained on the whole rendered dataset,
  :func:`graspsr_lib.grasp.detector_setup.cached_transfer_detector`); real images are never trained on.
* **Low-resolution detector**: Ours(360)'s network and training at input size ``360 / s`` (:func:`lowres_spec`):
  the project's training pipeline area-resizes its augmented 360 crop to that size (as for Ours(224)), so it is
  trained on low-resolution views of the same training images (and, for the real images, of the whole rendered
  dataset) and tested on the camera's image. It may train for more epochs than 03's detectors (07's
  ``lowres_epochs``): at 20 epochs they were still learning by the convergence rule, and an epoch at 90 or 180
  px costs a sixteenth or a quarter of one at 360.

Every training is judged by :func:`graspsr_lib.grasp.convergence.convergence` (validation plateau and 20
points over the trivial baseline on the same test images, :func:`judged`).
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from graspsr_lib.common.cache import Cache
from graspsr_lib.grasp import experiments as ex
from graspsr_lib.grasp.convergence import Convergence, convergence
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.crop import CROP_SIZE_PX
from graspsr_lib.grasp.detector_setup import DetectorSetup
from graspsr_lib.grasp.splits import SplitIndices
from graspsr_lib.grasp.training import DetectorSpec, LoadedImage, TrainConfig, TrainedDetector, cached_detector


def fold_split(setup: DetectorSetup, dataset: CornellDataset, *, k_folds: int, fold: int) -> SplitIndices:
    """03's object-wise split ``fold`` of ``k_folds`` (train, validation, test positions in ``dataset``)."""
    if not 0 <= fold < k_folds:
        raise ValueError(f"fold = {fold}: expected 0 <= fold < k_folds = {k_folds}")
    return ex.fold_splits(dataset, "object", k=k_folds, seed=setup.seed, val_fraction=setup.val_fraction,
                          min_val_images=setup.min_val_images)[fold]


def lowres_spec(setup: DetectorSetup, scale: int, row: ex.RowSpec = ex.OURS_360) -> DetectorSpec:
    """``row``'s detector (03's width and weights) at input size ``360 / scale``."""
    if scale not in (2, 4):
        raise ValueError(f"lowres_spec: scale {scale!r}; expected 2 or 4")
    return dataclasses.replace(setup.transfer_spec(row), input_size=CROP_SIZE_PX // scale)


def with_epochs(config: TrainConfig, epochs: int) -> TrainConfig:
    """``config`` with ``epochs`` passes (0: unchanged); the learning-rate schedule stretches with it."""
    if epochs < 0:
        raise ValueError(f"epochs = {epochs}: expected >= 0 (0 keeps the training config's {config.epochs})")
    return dataclasses.replace(config, epochs=epochs) if epochs else config


def fold_detector(setup: DetectorSetup, spec: DetectorSpec, dataset: CornellDataset, split: SplitIndices,
                  images: dict[int, LoadedImage], cache_root: Cache | Path, *, epochs: int = 0,
                  progress: bool = True) -> TrainedDetector:
    """``spec`` trained with 03's fold training config (``epochs`` passes instead when > 0) on ``split``'s
    training and validation parts (cached; for Ours(360) at 03's epochs this is 03's fold model)."""
    return cached_detector(spec, with_epochs(setup.config, epochs), dataset, split.train, split.val, cache_root,
                           images=images, device=setup.device, progress=progress)


def whole_dataset_detector(setup: DetectorSetup, spec: DetectorSpec, dataset: CornellDataset,
                           images: dict[int, LoadedImage], cache_root: Cache | Path, *, epochs: int = 0,
                           progress: bool = True) -> TrainedDetector:
    """``spec`` trained like 03's transfer detectors (whole ``dataset``, 03's transfer config, ``epochs``
    passes instead when > 0), cached."""
    parts = setup.transfer_split(dataset)
    return cached_detector(spec, with_epochs(setup.transfer_config, epochs), dataset, parts.train, parts.val,
                           cache_root, images=images, device=setup.device, progress=progress)


class Judged(NamedTuple):
    """A detector's :class:`~graspsr_lib.grasp.convergence.Convergence` and the scores it was judged on."""

    convergence: Convergence
    score: float
    trivial: float


def judged(trained: TrainedDetector, score_pct: float, train: Sequence[LoadedImage], test: Sequence[LoadedImage],
           *, selection: float = 0.25) -> Judged:
    """Convergence of ``trained`` (validation curve at ``selection``) given its test accuracy ``score_pct``
    and the trivial baseline fitted on ``train`` and scored on ``test`` at the detector's input size."""
    column = f"val_{ex.THRESHOLD_COLUMNS[selection]}"
    curve = trained.history[column].to_numpy(float) if column in trained.history else np.zeros(0)
    size = int(trained.model.config.input_size[0])
    trivial = ex.score_trivial(list(train), list(test), size)[0][selection]
    return Judged(convergence(curve, score_pct, trivial), float(score_pct), float(trivial))
