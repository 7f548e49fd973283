"""Table 2.1 and the claims it supports: cross-validation of the detector rows, trivial baseline, transfer.

Protocol (thesis Section 2.3.1 and ``docs/protocols.md``): five-fold cross-validation, image-wise (images shuffled
into folds) and object-wise (objects shuffled into folds, every image of an object in one fold; asserted when
the folds are built). For test fold ``k`` the other folds are the training data; a seeded share of them
(whole objects in the object-wise split) is held out for model selection, so the test fold never chooses
the epoch. Each test image is scored by its top-1 grasp on the label-free 360 crop (224: that crop
resized) with the rectangle metric at Jaccard 25/30/35/40% and angle < 30 degrees; images with no positive
inside the crop are not scored and are counted. A row's accuracy is the mean over the folds run, its spread
the standard deviation over them (``ddof = 1``; 0 folds -> not run, 1 fold -> no spread).

Every fold's training is judged converged or not (:mod:`graspsr_lib.grasp.convergence`: validation plateau
and at least 20 points above the trivial baseline of the same fold); every test image's outcome is kept
(:func:`image_outcomes`), so that the claims are judged on paired per-image outcomes
(:mod:`graspsr_lib.grasp.claims`, McNemar's test).

Trivial baseline: the crop-centre grasp with the mean opening and plate length and the most common angle
class of the training positives (in crop pixels at the row's input size).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from graspsr_lib.common import distributed
from graspsr_lib.common.cache import Cache
from graspsr_lib.grasp.convergence import convergence
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.crop import CROP_SIZE_PX, CroppedSample
from graspsr_lib.grasp.encoding import N_ANGLE_CLASSES, angle_to_class, class_to_angle
from graspsr_lib.grasp.metric import THESIS_JACCARD_THRESHOLDS, rectangle_metric_at_thresholds
from graspsr_lib.grasp.rectangles import corners_to_grasp
from graspsr_lib.grasp.splits import SplitIndices, check_disjoint_by_object, image_wise_folds, object_wise_folds, train_val_test
from graspsr_lib.grasp.training import (
    DetectorSpec,
    LoadedImage,
    TrainConfig,
    TrainedDetector,
    accuracy,
    cached_detector,
    evaluation_samples,
    predict_top1,
)
from graspsr_lib.report.compare import beside_thesis

Split = Literal["image", "object"]
SPLITS: tuple[str, ...] = ("image", "object")
THRESHOLD_COLUMNS = {t: f"{int(round(100 * t))}" for t in THESIS_JACCARD_THRESHOLDS}


@dataclass(frozen=True)
class RowSpec:
    """One "ours" row of Table 2.1: ``input_size`` (360 or 224), ``offset``, ``backbone``, ``channels``."""

    input_size: int
    offset: bool
    backbone: str
    channels: str

    def detector(self, width_mult: float, pretrained: str | None = None) -> DetectorSpec:
        return DetectorSpec(self.backbone, self.input_size, offset=self.offset, channels=self.channels,
                            width_mult=width_mult, pretrained=pretrained)

    def label(self) -> str:
        return self.detector(1.0).label()

    def thesis_key(self) -> dict[str, Any]:
        """The row's key columns as in the thesis's Table 2.1 CSV."""
        names = {"alexnet": "AlexNet", "darknet19": "Darknet-19", "resnet50": "ResNet-50"}
        return {"method": "Ours", "input_size": self.input_size, "offset": self.offset,
                "backbone": names[self.backbone], "data_type": {"rgb": "RGB", "rgd": "RG-D"}[self.channels]}


THESIS_ROWS: tuple[RowSpec, ...] = (
    RowSpec(360, True, "resnet50", "rgd"),
    RowSpec(360, True, "resnet50", "rgb"),
    RowSpec(360, True, "darknet19", "rgd"),
    RowSpec(360, True, "darknet19", "rgb"),
    RowSpec(360, False, "darknet19", "rgb"),
    RowSpec(224, True, "darknet19", "rgb"),
    RowSpec(360, True, "alexnet", "rgb"),
    RowSpec(224, False, "alexnet", "rgb"),
)
"""The eight "ours" rows of Table 2.1 in the thesis's order."""
OURS_360 = RowSpec(360, True, "darknet19", "rgb")
OURS_224 = RowSpec(224, True, "darknet19", "rgb")
CLAIM_ROWS: tuple[RowSpec, ...] = (
    OURS_360, RowSpec(360, False, "darknet19", "rgb"), OURS_224,
    RowSpec(360, True, "resnet50", "rgb"), RowSpec(360, True, "alexnet", "rgb"),
)
"""The five rows the thesis's claims rest on."""


@dataclass(frozen=True)
class Claim:
    """``better`` beats ``worse`` (each a list of row pairs that must all hold)."""

    name: str
    pairs: tuple[tuple[RowSpec, RowSpec], ...]


CLAIMS: tuple[Claim, ...] = (
    Claim("offset beats no offset", ((OURS_360, RowSpec(360, False, "darknet19", "rgb")),)),
    Claim("360 beats 224", ((OURS_360, OURS_224),)),
    Claim("Darknet-19 and ResNet-50 beat AlexNet", (
        (OURS_360, RowSpec(360, True, "alexnet", "rgb")),
        (RowSpec(360, True, "resnet50", "rgb"), RowSpec(360, True, "alexnet", "rgb")),
    )),
)


def row_from_label(label: str) -> RowSpec:
    """The :data:`THESIS_ROWS` entry whose :meth:`RowSpec.label` is ``label``; ``ValueError`` listing them."""
    for row in THESIS_ROWS:
        if row.label() == label:
            return row
    raise ValueError(f"row {label!r}: expected one of {[r.label() for r in THESIS_ROWS]}")


def fold_splits(dataset: CornellDataset, split: Split, *, k: int, seed: int, val_fraction: float,
                min_val_images: int = 0) -> list[SplitIndices]:
    """The ``k`` train/validation/test splits of ``dataset`` (positions); object-wise ones are checked
    disjoint by object between folds and between train, validation and test. The validation part is
    ``val_fraction`` of the training folds, grown to at least ``min_val_images`` images (whole objects
    object-wise; :func:`~graspsr_lib.grasp.splits.train_val_test`)."""
    if split not in SPLITS:
        raise ValueError(f"split: expected one of {SPLITS}, got {split!r}")
    image_ids = [s.image_id for s in dataset]
    object_ids = np.array([s.object_id for s in dataset])
    if split == "image":
        folds = image_wise_folds(image_ids, k, seed=seed)
        return [train_val_test(folds, i, val_fraction, seed=seed + i, min_val_images=min_val_images) for i in range(k)]
    folds = object_wise_folds(image_ids, object_ids, k, seed=seed)
    out = []
    for i in range(k):
        parts = train_val_test(folds, i, val_fraction, seed=seed + i, object_ids=object_ids,
                               min_val_images=min_val_images)
        check_disjoint_by_object([parts.train, parts.val, parts.test], object_ids)
        out.append(parts)
    return out


def trivial_grasp(train: Sequence[LoadedImage], input_size: int) -> np.ndarray:
    """The trivial baseline's grasp ``(5,)`` in crop pixels: crop centre, mean ``w`` and ``h`` of the training
    positives scaled to ``input_size``, and the most common of the 18 angle classes."""
    grasps = np.concatenate([corners_to_grasp(image.positives) for image in train if len(image.positives)])
    scale = input_size / CROP_SIZE_PX
    most_common = np.bincount(angle_to_class(grasps[:, 2]), minlength=N_ANGLE_CLASSES).argmax()
    theta = float(class_to_angle(np.array([most_common]))[0])
    return np.array([input_size / 2.0, input_size / 2.0, theta, grasps[:, 3].mean() * scale, grasps[:, 4].mean() * scale])


def score_trivial(train: Sequence[LoadedImage], test: Sequence[LoadedImage], input_size: int) -> tuple[dict[float, float], int]:
    """Accuracy (%) at the four thresholds of :func:`trivial_grasp` on ``test``, and the unscorable count."""
    samples = evaluation_samples(test, input_size)
    grasp = trivial_grasp(train, input_size)
    return accuracy(np.repeat(grasp[None], len(samples), axis=0), samples)


def _fold_row(split: str, fold: int, label: str, scores: dict[float, float], unscorable: int, n_test: int,
              extra: dict[str, Any]) -> dict[str, Any]:
    return {"split": split, "fold": fold, "row": label, "n_test": n_test, "unscorable": unscorable,
            **{THRESHOLD_COLUMNS[t]: v for t, v in scores.items()}, **extra}


@dataclass(frozen=True)
class Plan:
    """Which (row, split) runs how many folds; ``width_mult`` per backbone; the training config; the
    validation part (``val_fraction`` of the training folds, at least ``min_val_images`` images)."""

    folds: dict[tuple[str, str], int]
    width_mult: dict[str, float]
    config: TrainConfig
    k: int = 5
    val_fraction: float = 0.15
    seed: int = 0
    pretrained: dict[str, str] | None = None
    min_val_images: int = 0

    def __post_init__(self) -> None:
        for (label, split), n in self.folds.items():
            row_from_label(label)
            if split not in SPLITS:
                raise ValueError(f"plan: split {split!r} of row {label!r}; expected one of {SPLITS}")
            if not 0 <= n <= self.k:
                raise ValueError(f"plan: {n} folds for {label!r} {split}-wise; expected 0..{self.k}")


def image_outcomes(grasps: np.ndarray, samples: Sequence[CroppedSample], image_ids: Sequence[int]) -> pd.DataFrame:
    """One line per test image: ``image_id``, ``scorable`` and ``correct_25`` ... ``correct_40`` (the
    rectangle metric of its top-1 grasp, ``grasps`` ``(N, 5)`` in crop pixels; ``False`` when not scorable)."""
    scorable = np.array([s.scorable for s in samples], dtype=bool)
    frame = pd.DataFrame({"image_id": np.asarray(image_ids, dtype=np.int64), "scorable": scorable})
    index = np.flatnonzero(scorable)
    correct = rectangle_metric_at_thresholds(grasps[index], [samples[i].positives for i in index]) if len(index) \
        else {float(t): np.zeros(0, bool) for t in THESIS_JACCARD_THRESHOLDS}
    for t, column in THRESHOLD_COLUMNS.items():
        values = np.zeros(len(samples), dtype=bool)
        values[index] = correct[float(t)]
        frame[f"correct_{column}"] = values
    return frame


class CrossValidation(NamedTuple):
    """What :func:`cross_validate` returns: ``per_fold`` (one line per split, fold and row, the trivial
    baseline included, with ``converged`` and ``convergence_reason`` for the rows), the trained ``models``
    by ``(row label, split, fold)``, and ``outcomes`` (one line per split, fold, row and test image, see
    :func:`image_outcomes`)."""

    per_fold: pd.DataFrame
    models: dict[tuple[str, str, int], TrainedDetector]
    outcomes: pd.DataFrame


def cross_validate(dataset: CornellDataset, images: dict[int, LoadedImage], plan: Plan,
                   cache_root: Cache | Path, *,
                   device: str = "cpu", progress: bool = True,
                   fold_parallel: bool = False) -> CrossValidation:
    """Train and score every fold of ``plan``; returns (:class:`CrossValidation`) one row per (split, fold,
    row) plus the trivial baseline per (split, fold), the trained models by ``(row label, split, fold)`` and
    every test image's outcome. Each fold's training is judged by
    :func:`~graspsr_lib.grasp.convergence.convergence` on its validation curve at the selection threshold
    and its test score against the fold's trivial baseline, both at that threshold.

    ``cache_root``: the model cache (a ``Cache`` or its root folder) of :func:`cached_detector`.
    Under ``torchrun`` each training is data parallel over the ranks; with ``fold_parallel`` the
    trainings are instead shared out round robin (:func:`graspsr_lib.common.distributed.run_scheduled`),
    each trained once, alone on its rank, into the shared cache; then every rank scores the folds from the
    cache (the same rows on every rank)."""
    rows, models, outcomes = [], {}, []
    jobs = [(label, split, fold) for (label, split), n in plan.folds.items() for fold in range(n)]
    splits = {s: fold_splits(dataset, s, k=plan.k, seed=plan.seed, val_fraction=plan.val_fraction,
                             min_val_images=plan.min_val_images)
              for s in SPLITS if any(j[1] == s for j in jobs)}
    selection = plan.config.selection_jaccard
    trivial: dict[tuple[str, int], float] = {}

    def train_fold(job: tuple[str, str, int]) -> TrainedDetector:
        label, split, fold = job
        row = row_from_label(label)
        parts = splits[split][fold]
        return cached_detector(row.detector(plan.width_mult[row.backbone], (plan.pretrained or {}).get(row.backbone)),
                               plan.config, dataset, parts.train, parts.val, cache_root, images=images,
                               device=device, progress=progress)

    ctx = distributed.context()
    if fold_parallel and ctx.active:
        distributed.run_scheduled(jobs, lambda job: train_fold(job).record["key"], ctx)
        distributed.barrier(ctx)
    for split, parts in splits.items():
        used = sorted({fold for _, s, fold in jobs if s == split})
        for fold in used:
            train, test = [images[int(i)] for i in parts[fold].train], [images[int(i)] for i in parts[fold].test]
            scores, unscorable = score_trivial(train, test, CROP_SIZE_PX)
            trivial[(split, fold)] = scores[selection]
            rows.append(_fold_row(split, fold, "trivial baseline", scores, unscorable, len(test), {}))
    for label, split, fold in tqdm(jobs, desc="Table 2.1 folds", disable=not progress):
        row = row_from_label(label)
        width = plan.width_mult[row.backbone]
        parts = splits[split][fold]
        trained = train_fold((label, split, fold))
        test = evaluation_samples([images[int(i)] for i in parts.test], row.input_size)
        grasps = predict_top1(trained.model, test, row.channels, bf16=plan.config.bf16,
                              channels_last=plan.config.channels_last)
        scores, unscorable = accuracy(grasps, test)
        curve_column = f"val_{THRESHOLD_COLUMNS[selection]}"
        curve = trained.history[curve_column].to_numpy(float) if curve_column in trained.history else np.zeros(0)
        verdict = convergence(curve, scores[selection], trivial[(split, fold)])
        rows.append(_fold_row(split, fold, label, scores, unscorable, len(test), {
            "width_mult": width, "best_epoch": trained.record["best_epoch"],
            "epochs_done": int(trained.record.get("epochs_done", len(trained.history))),
            "train_seconds": trained.record["train_seconds"], "from_cache": trained.record["from_cache"],
            "pretrained": trained.record["pretrained"], "model_key": trained.record["key"],
            "converged": verdict.converged, "convergence_reason": verdict.reason,
            "plateau_gain_points": verdict.plateau_gain, "margin_over_trivial_points": verdict.margin}))
        outcomes.append(image_outcomes(grasps, test, [images[int(i)].image_id for i in parts.test]).assign(
            split=split, fold=fold, row=label))
        models[(label, split, fold)] = trained
    order = ["split", "fold", "row", "image_id"]
    outcome_frame = pd.concat(outcomes, ignore_index=True) if outcomes else pd.DataFrame(columns=order + ["scorable"])
    outcome_frame = outcome_frame[order + [c for c in outcome_frame.columns if c not in order]]
    return CrossValidation(pd.DataFrame(rows), models, outcome_frame)


def summarise(per_fold: pd.DataFrame) -> pd.DataFrame:
    """Mean and standard deviation over folds per (row, split) and threshold, with the fold count; where
    ``per_fold`` has a ``converged`` column, ``converged`` (every fold converged; ``None`` for the trivial
    baseline, which is not trained) and ``not_converged_folds`` (their fold numbers)."""
    columns = list(THRESHOLD_COLUMNS.values())
    out = []
    for (label, split), group in per_fold.groupby(["row", "split"], sort=False):
        entry: dict[str, Any] = {"row": label, "split": split, "folds": len(group)}
        for c in columns:
            entry[f"{c}_mean"] = float(group[c].mean())
            entry[f"{c}_std"] = float(group[c].std(ddof=1)) if len(group) > 1 else math.nan
        if "converged" in group:
            judged = group[group["converged"].notna()]
            failed = judged[~judged["converged"].astype(bool)]
            entry["converged"] = None if judged.empty else failed.empty
            entry["not_converged_folds"] = [int(f) for f in failed["fold"]]
        out.append(entry)
    return pd.DataFrame(out)


def transfer_scores(trained: TrainedDetector, row: RowSpec, real: Sequence[LoadedImage], *, bf16: bool,
                    channels_last: bool) -> tuple[dict[float, float], int]:
    """Accuracy (%) of a detector trained elsewhere on every ``real`` image, and the unscorable count."""
    samples: list[CroppedSample] = evaluation_samples(real, row.input_size)
    grasps = predict_top1(trained.model, samples, row.channels, bf16=bf16, channels_last=channels_last)
    return accuracy(grasps, samples)


def whole_dataset_split(dataset: CornellDataset, *, val_fraction: float, seed: int,
                        min_val_images: int = 0) -> SplitIndices:
    """All images for training except a seeded ``val_fraction`` of the objects (grown to at least
    ``min_val_images`` images) held out for model selection (no test part: the test data is elsewhere,
    e.g. real images)."""
    object_ids = np.array([s.object_id for s in dataset])
    folds = [np.arange(len(dataset)), np.zeros(0, dtype=np.int64)]
    parts = train_val_test(folds, 1, val_fraction, seed=seed, object_ids=object_ids, min_val_images=min_val_images)
    check_disjoint_by_object([parts.train, parts.val], object_ids)
    return parts


def transfer_detector(row: RowSpec, dataset: CornellDataset, images: dict[int, LoadedImage], config: TrainConfig,
                      width_mult: float, cache_root: Cache | Path, *, val_fraction: float, seed: int,
                      pretrained: str | None = None, device: str = "cpu", progress: bool = True,
                      min_val_images: int = 0) -> TrainedDetector:
    """``row`` trained on the whole ``dataset`` (see :func:`whole_dataset_split`), kept in the model cache
    ``cache_root`` (see :func:`cached_detector`): the models of the transfer experiment, which the robot
    trials reuse."""
    parts = whole_dataset_split(dataset, val_fraction=val_fraction, seed=seed, min_val_images=min_val_images)
    return cached_detector(row.detector(width_mult, pretrained), config, dataset, parts.train, parts.val,
                           cache_root, images=images, device=device, progress=progress)


def table_2_1(ours: pd.DataFrame, thesis: pd.DataFrame, *, keys: Sequence[str], value_columns: Sequence[str]) -> pd.DataFrame:
    """The "ours" rows of the thesis's Table 2.1 with our value beside each of the thesis's
    (:func:`~graspsr_lib.report.compare.beside_thesis`), followed by our other columns (spreads, costs)."""
    keys, value_columns = list(keys), list(value_columns)
    joined = beside_thesis(ours, thesis[thesis["method"] == "Ours"], keys=keys, value_columns=value_columns)
    extra = [c for c in ours.columns if c not in keys and c not in value_columns]
    return joined.merge(ours[keys + extra], on=keys, how="left", validate="one_to_one")
