"""What the two baseline reimplementations (Lenz, MultiGrasp) share: input checks, in-memory training
crops, flips, checkpoints, the training cache and the Cornell evaluation.

Checkpoints are :mod:`graspsr_lib.common.checkpoints` files (``weights_only=True``, their ``kind`` recorded
and checked); the training cache is the model cache (:mod:`graspsr_lib.common.cache`), keyed by the config,
the ordered image ids, the sha256 of every file read, the seed, the numerics package versions and the code
fingerprint of the baseline's module.

Coordinates follow :mod:`graspsr_lib.grasp.crop`: continuous pixels, x right, y down. A model's
``detect(rgb, depth, k)`` takes a square crop (uint8 ``(S, S, 3)``, float32 ``(S, S)`` metres) and
returns :class:`~graspsr_lib.grasp.inference.Detections` in that crop's pixels.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol, TypeVar

import cv2
import numpy as np
from graspsr_lib.common.cache import Cache, CacheKey, make_key
from graspsr_lib.common.checkpoints import CheckpointError
from graspsr_lib.common.checkpoints import load_checkpoint as load_plain_checkpoint
from graspsr_lib.common.checkpoints import save_checkpoint as save_plain_checkpoint
from graspsr_lib.common.provenance import sha256_file
from graspsr_lib.grasp.cornell import CornellDataset, CornellSample, sample_files
from graspsr_lib.grasp.crop import CroppedSample, CropWindow, crop_rectangles, crop_sample, evaluation_crop, training_crop
from graspsr_lib.grasp.inference import Detections
from graspsr_lib.grasp.metric import THESIS_JACCARD_THRESHOLDS, rectangle_metric_at_thresholds
from graspsr_lib.grasp.rectangles import corners_to_grasp, grasp_to_corners

MODEL_NAME = "model.pt"
"""The checkpoint file inside a baseline's cache entry."""


class Detector(Protocol):
    name: str

    def detect(self, rgb: np.ndarray, depth: np.ndarray, k: int = 5) -> Detections: ...


def check_crop(rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(rgb, depth)`` as uint8 ``(S, S, 3)`` and float32 ``(S, S)``; ``ValueError`` naming what was expected."""
    rgb = np.asarray(rgb)
    depth = np.asarray(depth)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] != rgb.shape[1] or rgb.dtype != np.uint8:
        raise ValueError(
            f"rgb: expected a square uint8 crop (S, S, 3) with 3 channels R, G, B, got shape {rgb.shape} "
            f"dtype {rgb.dtype}"
        )
    if depth.shape != rgb.shape[:2]:
        raise ValueError(f"depth: expected float metres of shape {rgb.shape[:2]} (the crop's (S, S)), got {depth.shape}")
    return rgb, np.asarray(depth, dtype=np.float32)


def resize_crop(rgb: np.ndarray, depth: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The crop resized to ``size`` (area interpolation) and the factor ``S / size`` back to the given crop."""
    side = rgb.shape[0]
    if side == size:
        return rgb, depth, 1.0
    resized_rgb = cv2.resize(rgb, (size, size), interpolation=cv2.INTER_AREA)
    resized_depth = cv2.resize(depth, (size, size), interpolation=cv2.INTER_AREA)
    return resized_rgb, resized_depth, side / size


def detections_from(grasps: np.ndarray, probability: np.ndarray, scale: float) -> Detections:
    """Detections of grasps ``(K, 5)`` in model-input pixels, scaled by ``scale`` into the caller's crop."""
    corners = grasp_to_corners(np.asarray(grasps, dtype=np.float64).reshape(-1, 5)) * scale
    return Detections(corners=corners, grasps=corners_to_grasp(corners), probability=np.asarray(probability, np.float64))


@dataclass(frozen=True)
class PreloadedSample:
    """The part of a Cornell image any training crop can reach, kept in memory.

    ``rgb`` uint8 ``(H, W, 3)`` and ``depth`` float32 ``(H, W)`` of the image region at ``(left, top)``;
    ``positives`` / ``negatives`` ``(P, 4, 2)`` / ``(Q, 4, 2)`` in image pixels.
    """

    image_id: int
    left: int
    top: int
    rgb: np.ndarray
    depth: np.ndarray
    positives: np.ndarray
    negatives: np.ndarray
    image_shape: tuple[int, int]


def preload(sample: CornellSample, *, size: int, max_jitter_px: int) -> PreloadedSample:
    """Read ``sample`` and keep the region covered by every training crop of ``size`` with the jitter."""
    rgb = sample.load_rgb()
    depth = sample.load_depth()
    shape = rgb.shape[:2]
    centre = evaluation_crop(shape, size=size)
    left = max(0, centre.left - max_jitter_px)
    top = max(0, centre.top - max_jitter_px)
    right = min(shape[1], centre.left + size + max_jitter_px)
    bottom = min(shape[0], centre.top + size + max_jitter_px)
    return PreloadedSample(
        image_id=sample.image_id,
        left=left,
        top=top,
        rgb=rgb[top:bottom, left:right].copy(),
        depth=depth[top:bottom, left:right].copy(),
        positives=sample.positives,
        negatives=sample.negatives,
        image_shape=shape,
    )


def random_training_crop(
    sample: PreloadedSample, rng: np.random.Generator, *, size: int, output_size: int, max_jitter_px: int
) -> CroppedSample:
    """A :func:`~graspsr_lib.grasp.crop.training_crop` of the preloaded region (a ``CroppedSample``)."""
    window = training_crop(rng, sample.image_shape, size=size, output_size=output_size, max_jitter_px=max_jitter_px)
    local = CropWindow(window.left - sample.left, window.top - sample.top, window.size, window.output_size)
    offset = np.array([sample.left, sample.top], dtype=np.float64)
    return crop_sample(sample.rgb, sample.depth, sample.positives - offset, sample.negatives - offset, local)


def flip_crop(
    rgb: np.ndarray, depth: np.ndarray, rectangles: Sequence[np.ndarray], *, horizontal: bool, vertical: bool
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Mirror a square crop (and its ``(N, 4, 2)`` rectangles) left-right and/or top-bottom.

    Continuous coordinates map ``x -> S - x``; the corner order is kept, so ``p0 -> p1`` stays the opening.
    """
    side = rgb.shape[0]
    out = [np.asarray(r, dtype=np.float64).copy() for r in rectangles]
    if horizontal:
        rgb, depth = rgb[:, ::-1], depth[:, ::-1]
        for r in out:
            r[..., 0] = side - r[..., 0]
    if vertical:
        rgb, depth = rgb[::-1], depth[::-1]
        for r in out:
            r[..., 1] = side - r[..., 1]
    return np.ascontiguousarray(rgb), np.ascontiguousarray(depth), out


def save_checkpoint(path: Path, kind: str, config: dict[str, Any], payload: dict[str, Any]) -> None:
    """Write a ``kind`` checkpoint ``{"format", "kind", "config", **payload}`` atomically (folders created);
    ``payload`` holds tensors and plain values only (``TypeError`` otherwise)."""
    save_plain_checkpoint(Path(path), kind, {"config": config, **payload})


def load_checkpoint(path: Path, kind: str, config: dict[str, Any] | None) -> dict[str, Any]:
    """Read a checkpoint of ``kind`` with ``weights_only=True``; :class:`CheckpointError` (a ``ValueError``)
    naming ``path`` for a missing, corrupt or foreign file, a pickle holding code, another kind or format,
    or (when ``config`` is given) a model trained with another config."""
    path = Path(path)
    data = load_plain_checkpoint(path, kind)
    if not isinstance(data.get("config"), dict):
        raise CheckpointError(f"{path}: a {kind!r} checkpoint without its config; expected one written by "
                              "save_checkpoint")
    if config is not None and data["config"] != config:
        changed = sorted(k for k in set(config) | set(data["config"]) if config.get(k) != data["config"].get(k))
        raise CheckpointError(f"{path}: trained with another config (differs in {changed}); expected {config}")
    return data


def training_key(kind: str, config: dict[str, Any], dataset: CornellDataset, indices: Sequence[int], *,
                 entry: str) -> CacheKey:
    """The cache key of a baseline trained by the code of module ``entry`` on ``dataset[indices]``.

    ``kind`` is the cache kind (``"baseline/lenz"``); config: ``config`` and the ordered image ids; files:
    ``{"train:<image id>/<file name>": sha256}`` of every file read; seeds: ``config["seed"]`` when present.
    """
    files: dict[str, str] = {}
    image_ids = []
    for index in indices:
        sample = dataset[int(index)]
        image_ids.append(int(sample.image_id))
        for path in sample_files(sample):
            files[f"train:{sample.image_id}/{path.name}"] = sha256_file(path)
    seeds = {"seed": int(config["seed"])} if "seed" in config else {}
    return make_key(kind, entries=[entry], config={"config": config, "train_images": image_ids}, files=files,
                    seeds=seeds)


ModelT = TypeVar("ModelT")


def cached_training(
    key: CacheKey,
    cache: Cache | Path,
    *,
    train: Callable[[], ModelT],
    load: Callable[[Path], ModelT],
    save: Callable[[ModelT, Path], None],
) -> ModelT:
    """``load`` the model of the cache entry of ``key`` (:func:`training_key`), ``<cache root>/<kind>/<key>/``
    :data:`MODEL_NAME`, else ``train`` it and ``save`` it there (published complete, under the entry lock).

    ``cache`` is a :class:`~graspsr_lib.common.cache.Cache` or its root folder (e.g. ``paths.cache_dir()``).
    """
    store = cache if isinstance(cache, Cache) else Cache(Path(cache))
    built: list[ModelT] = []

    def build(staged: Path, work: Path) -> None:
        model = train()
        save(model, staged / MODEL_NAME)
        built.append(model)

    folder, _ = store.get_or_build(key, build)
    return built[0] if built else load(folder / MODEL_NAME)


def check_indices(dataset: CornellDataset, indices: Sequence[int]) -> np.ndarray:
    """``indices`` as int64 positions into ``dataset``; ``ValueError`` when empty or out of range."""
    positions = np.asarray(indices, dtype=np.int64).reshape(-1)
    if positions.size == 0:
        raise ValueError("indices: expected at least one training image, got none")
    if positions.min() < 0 or positions.max() >= len(dataset):
        raise ValueError(f"indices: expected positions in [0, {len(dataset)}), got {positions.min()}..{positions.max()}")
    return positions


class CornellScore(NamedTuple):
    """Top-1 rectangle-metric accuracy on the label-free evaluation crop.

    ``accuracy``: Jaccard threshold -> accuracy in % of the scored images; ``n_scored`` images had a
    positive inside the crop, ``n_unscorable`` had none (not scored); ``image_ids`` of the scored images
    with ``correct`` (threshold -> ``(n_scored,)`` bool); ``ms_per_image`` the mean ``detect`` time.
    """

    accuracy: dict[float, float]
    n_scored: int
    n_unscorable: int
    image_ids: np.ndarray
    correct: dict[float, np.ndarray]
    ms_per_image: float


def score_on_cornell(
    model: Detector,
    dataset: CornellDataset,
    indices: Sequence[int],
    *,
    size: int = 360,
    thresholds: Sequence[float] = THESIS_JACCARD_THRESHOLDS,
) -> CornellScore:
    """Top-1 of ``model.detect`` on each image's :func:`evaluation_crop` of ``size`` (no resize), scored
    with :func:`rectangle_metric_at_thresholds` (30 degrees) against the positives inside the crop."""
    predictions, truths, ids, unscorable, seconds = [], [], [], 0, 0.0
    for index in check_indices(dataset, indices):
        sample = dataset[int(index)]
        rgb = sample.load_rgb()
        window = evaluation_crop(rgb.shape[:2], size=size)
        positives, _ = crop_rectangles(sample.positives, window)
        if len(positives) == 0:
            unscorable += 1
            continue
        start = time.perf_counter()
        detections = model.detect(window.apply(rgb), window.apply(sample.load_depth()), k=1)
        seconds += time.perf_counter() - start
        predictions.append(detections.corners[0])
        truths.append(positives)
        ids.append(sample.image_id)
    if not predictions:
        raise ValueError("indices: no image has a positive rectangle inside the evaluation crop; nothing to score")
    correct = rectangle_metric_at_thresholds(np.stack(predictions), truths, jaccard_thresholds=thresholds)
    return CornellScore(
        accuracy={t: 100.0 * float(c.mean()) for t, c in correct.items()},
        n_scored=len(predictions),
        n_unscorable=unscorable,
        image_ids=np.array(ids, dtype=np.int64),
        correct=correct,
        ms_per_image=1000.0 * seconds / len(predictions),
    )


def evaluate_on_cornell(model: Detector, dataset: CornellDataset, indices: Sequence[int]) -> dict[float, float]:
    """Jaccard threshold (0.25, 0.30, 0.35, 0.40) -> top-1 accuracy in %; see :func:`score_on_cornell`."""
    return score_on_cornell(model, dataset, indices).accuracy
