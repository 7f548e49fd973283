"""Real reference images: the rendered-trained Ours(360) fine-tuned on real training folds (issue 11, item 9).

Training a detector from scratch on the training folds of the 49 real reference images (33 images) learns
nothing. Instead the detector trained on the whole rendered dataset (the transfer model of 03, which the robot
trials use) starts the training (:attr:`~graspsr_lib.grasp.training.DetectorSpec.init_from`, its cached
weights file) and is fine-tuned on the real training folds of an object-wise ``k``-fold split of the real
images; it is scored on the real test fold. The checkpoint (epoch) is selected on a validation part of whole
objects of the real *training* folds (:func:`~graspsr_lib.grasp.experiments.fold_splits`): a real test image
never trains, and never chooses a checkpoint.

Beside each fine-tuned fold, on the same test images: the rendered-trained model as it is (no real image
seen) and the trivial baseline fitted on the real training folds, so that the fold's gain from fine-tuning
reads off the table.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pandas as pd

from graspsr_lib.common.cache import Cache
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.experiments import (
    THRESHOLD_COLUMNS,
    CrossValidation,
    RowSpec,
    fold_splits,
    image_outcomes,
    score_trivial,
)
from graspsr_lib.grasp.crop import CROP_SIZE_PX
from graspsr_lib.grasp.training import (
    MODEL_NAME,
    LoadedImage,
    TrainConfig,
    TrainedDetector,
    accuracy,
    as_cache,
    cached_detector,
    evaluation_samples,
    predict_top1,
)

FINE_TUNED = "fine-tuned on the real training folds"
RENDERED_ONLY = "rendered-trained, no real image"
TRIVIAL = "trivial baseline fitted on the real training folds"


def base_weights(base: TrainedDetector, cache_root: Cache | Path) -> Path:
    """The cached weights file of ``base`` (a :func:`~graspsr_lib.grasp.training.cached_detector` result);
    ``ValueError`` naming the row when it has no cache key or its entry holds no weights."""
    if base.key is None:
        raise ValueError(f"base detector {base.model.config.describe()}: no cache key; fine-tuning starts from a "
                         "cached detector (cached_detector / DetectorSetup.transfer_detector)")
    path = as_cache(cache_root).entry_dir(base.key) / MODEL_NAME
    if not path.is_file():
        raise ValueError(f"base detector: no weights at {path} (cache entry {base.key.short})")
    return path


def fine_tune_folds(base: TrainedDetector, row: RowSpec, dataset: CornellDataset, images: dict[int, LoadedImage],
                    config: TrainConfig, cache_root: Cache | Path, *, k: int = 3, seed: int = 0,
                    val_fraction: float = 0.15, min_val_images: int = 0, device: str = "cpu",
                    progress: bool = True) -> CrossValidation:
    """Fine-tune ``base`` (the rendered-trained detector of ``row``) on each of the ``k`` object-wise training
    folds of ``dataset`` (the real images, ``images`` by position) with ``config``, selecting the epoch on
    the fold's validation objects, and score it on the fold's test images.

    Returns a :class:`~graspsr_lib.grasp.experiments.CrossValidation`: ``per_fold`` one line per fold and
    model (``model`` :data:`FINE_TUNED`, :data:`RENDERED_ONLY`, :data:`TRIVIAL`; accuracy % at the four
    thresholds, test and validation sizes, selected epoch), the fine-tuned ``models`` by ``(row label,
    "object", fold)``, and the per-image ``outcomes`` of both detectors.
    """
    start = base_weights(base, cache_root)
    spec = dataclasses.replace(row.detector(base.model.config.width_mult), init_from=str(start))
    splits = fold_splits(dataset, "object", k=k, seed=seed, val_fraction=val_fraction, min_val_images=min_val_images)
    rows: list[dict[str, Any]] = []
    models: dict[tuple[str, str, int], TrainedDetector] = {}
    outcomes = []
    for fold, parts in enumerate(splits):
        train = [images[int(i)] for i in parts.train]
        test_images = [images[int(i)] for i in parts.test]
        test = evaluation_samples(test_images, row.input_size)
        ids = [image.image_id for image in test_images]
        common = {"fold": fold, "n_train": len(parts.train), "n_val": len(parts.val), "n_test": len(parts.test)}
        tuned = cached_detector(spec, config, dataset, parts.train, parts.val, cache_root, images=images,
                                device=device, progress=progress)
        models[(row.label(), "object", fold)] = tuned
        for label, model, extra in ((FINE_TUNED, tuned.model, {"best_epoch": tuned.record["best_epoch"],
                                                               "model_key": tuned.record["key"]}),
                                    (RENDERED_ONLY, base.model, {"best_epoch": None, "model_key": base.record.get("key")})):
            grasps = predict_top1(model, test, row.channels, bf16=config.bf16, channels_last=config.channels_last)
            scores, unscorable = accuracy(grasps, test)
            rows.append({**common, "model": label, "unscorable": unscorable,
                         **{THRESHOLD_COLUMNS[t]: v for t, v in scores.items()}, **extra})
            outcomes.append(image_outcomes(grasps, test, ids).assign(fold=fold, model=label))
        scores, unscorable = score_trivial(train, test_images, CROP_SIZE_PX)
        rows.append({**common, "model": TRIVIAL, "unscorable": unscorable,
                     **{THRESHOLD_COLUMNS[t]: v for t, v in scores.items()}, "best_epoch": None, "model_key": None})
    return CrossValidation(pd.DataFrame(rows), models, pd.concat(outcomes, ignore_index=True))


def summarise_fine_tuning(per_fold: pd.DataFrame) -> pd.DataFrame:
    """One line per model: folds, test images pooled, unscorable, and the accuracy (%) pooled over the folds'
    scorable test images (each fold's mean weighted by its scorable count)."""
    out = []
    for label, group in per_fold.groupby("model", sort=False):
        scorable = (group["n_test"] - group["unscorable"]).clip(lower=0)
        entry: dict[str, Any] = {"model": label, "folds": len(group), "n_test": int(group["n_test"].sum()),
                                 "unscorable": int(group["unscorable"].sum())}
        for column in THRESHOLD_COLUMNS.values():
            total = float(scorable.sum())
            entry[column] = float((group[column] * scorable).sum() / total) if total else float("nan")
        out.append(entry)
    return pd.DataFrame(out)
