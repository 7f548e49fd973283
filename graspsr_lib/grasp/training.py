"""Training the grasp detector (thesis Section 2.3.1): augmented epochs, checkpoints, resume, selection, cache.

One training run (:func:`train_detector`):

* each epoch draws a fresh augmentation of every training image (:mod:`graspsr_lib.grasp.augment`) from a
  generator seeded by ``(seed, epoch, image index)``, visits the images in an order drawn from a generator
  seeded by ``(seed, epoch)`` (so neither depends on how the batches are split over processes), and
  takes Adam steps on :func:`~graspsr_lib.grasp.loss.grasp_loss`; the learning rate follows a cosine
  schedule computed from the epoch number;
* after each epoch the model is scored on the validation images (the label-free evaluation crop, no
  augmentation) by the rectangle metric at the selection threshold; the weights of the best epoch are kept
  (model selection on a validation part of the training folds only, never on the test fold);
* after each epoch a checkpoint (weights, optimizer state, history, best weights) is written atomically, so
  a killed run resumes where it stopped. Nothing else carries state between epochs (the per-epoch generator
  are functions of the seed, the epoch and the image index, no dropout is used, batch norm is deterministic), so on the same
  machine and thread count a resumed run ends with the same weights as an uninterrupted one.

:func:`cached_detector` keeps a finished run in the model cache (:mod:`graspsr_lib.common.cache`) under the key
of :func:`run_key`: the detector spec, the training config, the device, the ordered training and validation
image ids, the sha256 of every file read (and of the ImageNet weights), the seed, the numerics package
versions and the code fingerprint of this module's import closure (loss, encoding, augmentation, detector,
backbones, crops, metric...), so later notebooks (the robot trials) reuse it and a change of that code
trains again instead of serving a model of the old code.

Under ``torchrun`` (:mod:`graspsr_lib.common.distributed`) a run is data parallel over the ranks with the
global batch ``batch_size`` (see :func:`train_detector`); the world size and backend are recorded but are not
part of the cache key: a 2-process run gives the 1-process losses and weights to float rounding (the
gradient all-reduce sums in another order; ``tests/common/test_distributed.py`` checks 1e-4 relative), the
same kind of difference as another thread count, which the key also leaves out.

Every checkpoint is read with ``weights_only=True``: the resume file :data:`CHECKPOINT_NAME` is a
:data:`RESUME_KIND` checkpoint, the cached model a detector checkpoint
(:data:`~graspsr_lib.grasp.detector.CHECKPOINT_KIND`).
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from graspsr_lib.grasp.augment import AugmentConfig, augmented_sample, random_transform
from graspsr_lib.grasp.cornell import CornellDataset, CornellSample, sample_files
from graspsr_lib.grasp.crop import CROP_SIZE_PX, CroppedSample, crop_sample, evaluation_crop, rgd_input
from graspsr_lib.grasp.detector import (
    GraspDetector,
    build_detector,
    load_checkpoint,
    save_checkpoint,
)
from graspsr_lib.grasp.loss import LossConfig, grasp_loss
from graspsr_lib.grasp.metric import THESIS_JACCARD_THRESHOLDS, rectangle_metric_at_thresholds
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.common.cache import Cache, CacheKey, make_key
from graspsr_lib.common.distributed import (
    DistContext,
    all_reduce_sum,
    barrier,
    broadcast_object,
    context,
    shard,
    unwrap,
    wrap_model,
)
from graspsr_lib.common.checkpoints import load_checkpoint as load_plain_checkpoint
from graspsr_lib.common.checkpoints import save_checkpoint as save_plain_checkpoint
from graspsr_lib.common.precision import resolve_bf16
from graspsr_lib.common.provenance import sha256_file

CHECKPOINT_NAME = "last.pt"
MODEL_NAME = "model.pt"
RECORD_NAME = "training.json"
CACHE_KIND = "detector"
"""The model-cache kind of a trained detector (entries ``<cache>/detector/<digest>/``)."""
RESUME_KIND = "grasp_detector_resume"
"""The checkpoint kind of :data:`CHECKPOINT_NAME` (weights, optimizer state, history, best weights)."""


class LoadedImage(NamedTuple):
    """One Cornell-format image in memory: uint8 ``(480, 640, 3)`` RGB, float32 ``(480, 640)`` depth in metres,
    rectangles ``(P, 4, 2)`` / ``(Q, 4, 2)`` in image pixels."""

    image_id: int
    object_id: int
    rgb: np.ndarray
    depth: np.ndarray
    positives: np.ndarray
    negatives: np.ndarray


def load_images(dataset: CornellDataset, indices: Sequence[int] | None = None, *, depth: bool = True,
                progress: bool = True) -> list[LoadedImage]:
    """Read the images at ``indices`` (all by default) into memory; depth is read only when ``depth``
    (else zeros), since the RGB rows need none. Invalid depth (NaN, 0) is kept: the RG-D input maps it to 0
    (:func:`~graspsr_lib.grasp.crop.rgd_input`)."""
    chosen = range(len(dataset)) if indices is None else [int(i) for i in indices]
    out = []
    for i in tqdm(chosen, desc="reading images", disable=not progress, mininterval=2.0):
        sample: CornellSample = dataset[i]
        rgb = sample.load_rgb()
        d = sample.load_depth() if depth else np.zeros(rgb.shape[:2], np.float32)
        out.append(LoadedImage(sample.image_id, sample.object_id, rgb, d, sample.positives, sample.negatives))
    return out


@dataclass(frozen=True)
class DetectorSpec:
    """What to build: the arguments of :func:`~graspsr_lib.grasp.detector.build_detector` that a run varies.

    ``pretrained``: path of local ImageNet weights or ``None`` (random initialisation, recorded as such).
    """

    backbone: str
    input_size: int
    offset: bool = True
    channels: str = "rgb"
    width_mult: float = 1.0
    pretrained: str | None = None

    def build(self, seed: int) -> GraspDetector:
        """The detector with weights initialised from ``torch.manual_seed(seed)``."""
        torch.manual_seed(seed)
        return build_detector(
            self.backbone, input_size=self.input_size, width_mult=self.width_mult, offset=self.offset,
            channels=self.channels, pretrained=None if self.pretrained is None else Path(self.pretrained),
        )

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def label(self) -> str:
        """E.g. ``Darknet-19 360 offset RGB``."""
        names = {"alexnet": "AlexNet", "darknet19": "Darknet-19", "resnet50": "ResNet-50"}
        data = {"rgb": "RGB", "rgd": "RG-D"}[self.channels]
        return f"{names.get(self.backbone, self.backbone)} {self.input_size} {'offset' if self.offset else 'no offset'} {data}"


@dataclass(frozen=True)
class TrainConfig:
    """How a detector is trained; ``as_dict()`` goes with every result.

    ``epochs`` passes over the training images, ``batch_size`` images per step, Adam with
    ``learning_rate`` (cosine decay to 5% over the epochs after ``warmup_epochs`` of linear warm-up) and
    ``weight_decay``; ``bf16`` autocast (``True``, ``False`` or ``"auto"``: bf16 only on a CPU with native
    bf16, see :func:`graspsr_lib.common.precision.resolve_bf16`; resolved when the config is made, so
    ``as_dict()`` and the cache key hold the precision actually used; for a CUDA run resolve with
    ``device="cuda"`` and pass the bool) and ``channels_last`` memory layout; ``selection_jaccard``: the
    Jaccard threshold of the validation accuracy that selects the epoch.
    """

    epochs: int = 30
    batch_size: int = 8
    learning_rate: float = 1e-3
    weight_decay: float = 5e-4
    warmup_epochs: int = 1
    seed: int = 0
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    bf16: bool | str = False
    channels_last: bool = True
    selection_jaccard: float = 0.25

    def __post_init__(self) -> None:
        object.__setattr__(self, "bf16", resolve_bf16(self.bf16, name="TrainConfig.bf16"))
        for name in ("epochs", "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"TrainConfig.{name}: expected a positive integer, got {value!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"TrainConfig.learning_rate: expected > 0, got {self.learning_rate}")
        if self.selection_jaccard not in THESIS_JACCARD_THRESHOLDS:
            raise ValueError(f"TrainConfig.selection_jaccard: expected one of {THESIS_JACCARD_THRESHOLDS}, "
                             f"got {self.selection_jaccard}")

    def as_dict(self) -> dict[str, Any]:
        values = asdict(self)
        values["augment"] = self.augment.as_dict()
        values["loss"] = self.loss.as_dict()
        return values

    def learning_rate_at(self, epoch: int) -> float:
        """Learning rate of ``epoch`` (0-based): linear warm-up, then cosine from ``learning_rate`` to 5% of it."""
        if epoch < self.warmup_epochs:
            return self.learning_rate * (epoch + 1) / (self.warmup_epochs + 1)
        span = max(1, self.epochs - self.warmup_epochs)
        progress = (epoch - self.warmup_epochs) / span
        return self.learning_rate * (0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * progress)))


def network_input(sample: CroppedSample, channels: str) -> np.ndarray:
    """float32 ``(3, S, S)`` in [0, 1]: RGB / 255, or R, G and normalised depth for ``"rgd"``."""
    if channels == "rgb":
        image = sample.rgb.astype(np.float32) / 255.0
    elif channels == "rgd":
        image = rgd_input(sample.rgb, sample.depth)
    else:
        raise ValueError(f"channels: expected 'rgb' or 'rgd', got {channels!r}")
    return np.ascontiguousarray(image.transpose(2, 0, 1))


def evaluation_samples(images: Sequence[LoadedImage], input_size: int) -> list[CroppedSample]:
    """The label-free test crop of every image (360 window, resized to ``input_size``)."""
    out = []
    for image in images:
        window = evaluation_crop(image.rgb.shape[:2], size=CROP_SIZE_PX, output_size=input_size)
        out.append(crop_sample(image.rgb, image.depth, image.positives, image.negatives, window))
    return out


def _as_batch(inputs: np.ndarray, channels_last: bool) -> torch.Tensor:
    """``(N, 3, S, S)`` float32 array -> tensor, in channels-last memory layout when asked."""
    x = torch.from_numpy(inputs)
    return x.contiguous(memory_format=torch.channels_last) if channels_last else x


def predict_top1(model: GraspDetector, samples: Sequence[CroppedSample], channels: str, *,
                 bf16: bool = False, channels_last: bool = True, batch_size: int = 16) -> np.ndarray:
    """Top-1 grasps ``(N, 5)`` ``[x, y, theta, w, h]`` in crop pixels (eval mode, no gradient, on the model's
    device)."""
    model.eval()
    device = next(model.parameters()).device
    out = []
    with torch.no_grad():
        for start in range(0, len(samples), batch_size):
            chunk = samples[start : start + batch_size]
            x = _as_batch(np.stack([network_input(s, channels) for s in chunk]), channels_last).to(device)
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                raw = model(x)
            decoded = model.decode(raw.float())
            best = decoded.probability.argmax(dim=1)
            out.append(decoded.grasps[torch.arange(len(best), device=device), best].double().cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, 5))


def accuracy(grasps: np.ndarray, samples: Sequence[CroppedSample]) -> tuple[dict[float, float], int]:
    """Rectangle-metric accuracy (%) of top-1 ``grasps`` ``(N, 5)`` at the thesis's four thresholds over the
    scorable samples, and the number of samples not scorable (no positive inside the crop)."""
    scorable = [i for i, s in enumerate(samples) if s.scorable]
    if not scorable:
        return {float(t): math.nan for t in THESIS_JACCARD_THRESHOLDS}, len(samples)
    correct = rectangle_metric_at_thresholds(grasps[scorable], [samples[i].positives for i in scorable])
    return {t: 100.0 * float(v.mean()) for t, v in correct.items()}, len(samples) - len(scorable)


class TrainedDetector(NamedTuple):
    """A finished run: the model at its selected epoch, the per-epoch history, the record saved with it, and
    (from :func:`cached_detector`) its cache key, whose ``as_record()`` goes with exported weights."""

    model: GraspDetector
    history: pd.DataFrame
    record: dict[str, Any]
    key: CacheKey | None = None


def epoch_order(config: TrainConfig, epoch: int, n_images: int) -> np.ndarray:
    """The order ``(n_images,)`` in which ``epoch`` (0-based) visits the training images: a permutation
    drawn from ``default_rng([seed, epoch])``, the same on every rank."""
    return np.random.default_rng([config.seed, epoch]).permutation(n_images)


def augmented_training_sample(image: LoadedImage, spec: DetectorSpec, config: TrainConfig, epoch: int,
                              index: int) -> CroppedSample:
    """The augmentation of training image ``index`` (its position in the training list) in ``epoch``: drawn
    from ``default_rng([seed, epoch, index])``, so it depends on neither the visiting order nor the rank."""
    rng = np.random.default_rng([config.seed, epoch, int(index)])
    transform = random_transform(rng, image.rgb.shape[:2], size=CROP_SIZE_PX, output_size=spec.input_size,
                                 config=config.augment)
    return augmented_sample(image.rgb, image.depth, image.positives, image.negatives, transform)


def epoch_batches(images: Sequence[LoadedImage], spec: DetectorSpec, config: TrainConfig,
                  epoch: int) -> tuple[list[list[CroppedSample]], int]:
    """The global batches of ``epoch``: the scorable augmented samples in :func:`epoch_order`, cut into
    batches of ``config.batch_size`` (the last one may be shorter), and the number of samples skipped
    (no positive rectangle left inside the augmented crop). Identical on every rank."""
    samples = []
    order = epoch_order(config, epoch, len(images))
    for i in order:
        sample = augmented_training_sample(images[int(i)], spec, config, epoch, int(i))
        if sample.scorable:
            samples.append(sample)
    batches = [samples[k : k + config.batch_size] for k in range(0, len(samples), config.batch_size)]
    return batches, len(order) - len(samples)


def _epoch(model: torch.nn.Module, optimizer: torch.optim.Optimizer, images: Sequence[LoadedImage],
           spec: DetectorSpec, config: TrainConfig, epoch: int, progress: bool,
           ctx: DistContext) -> tuple[dict[str, float], list[float]]:
    """One epoch of Adam steps; returns the history row's training columns and the loss of every step
    (the loss of the whole global batch, also under DDP).

    ``config.batch_size`` is the global batch: under DDP (``ctx.active``) rank r takes its
    :func:`~graspsr_lib.common.distributed.shard` of each batch and its loss is scaled by
    ``n_local * world_size / n_global``, so the averaged gradient is that of the one-process batch mean.
    """
    for group in optimizer.param_groups:
        group["lr"] = config.learning_rate_at(epoch)
    batches, skipped = epoch_batches(images, spec, config, epoch)
    model.train()
    core = unwrap_for_calls(model)
    device = next(model.parameters()).device
    losses: list[float] = []
    bar = tqdm(batches, desc=f"epoch {epoch + 1}/{config.epochs}", disable=not progress or not ctx.is_main,
               leave=False, mininterval=2.0)
    for batch in bar:
        chunk = batch[shard(len(batch), ctx.rank, ctx.world_size)]
        if chunk:
            x = _as_batch(np.stack([network_input(s, spec.channels) for s in chunk]), config.channels_last)
        else:  # a rank with an empty slice still takes part in the collectives
            x = torch.zeros((0, 3, spec.input_size, spec.input_size))
        x = x.to(device)
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=config.bf16):
            raw = model(x)
        if chunk:
            targets = core.encode_targets([s.positives for s in chunk], raw.shape[-2:],
                                          assignment=config.loss.assignment).to(device)
            local = grasp_loss(raw.float(), targets, config.loss).total * (len(chunk) / len(batch))
        else:
            local = raw.float().sum() * 0.0
        optimizer.zero_grad(set_to_none=True)
        (local * ctx.world_size).backward()
        optimizer.step()
        losses.append(all_reduce_sum(float(local.detach()), ctx, device))
    row = {"train_loss": float(np.mean(losses)) if losses else 0.0, "train_images": sum(len(b) for b in batches),
           "train_skipped": skipped}
    return row, losses


def unwrap_for_calls(model: torch.nn.Module) -> GraspDetector:
    """The detector whose methods (``encode_targets``, ``decode``) to call: the module inside DDP."""
    return model.module if hasattr(model, "module") and isinstance(model.module, GraspDetector) else model


def train_detector(spec: DetectorSpec, train: Sequence[LoadedImage], val: Sequence[LoadedImage],
                   config: TrainConfig, run_dir: Path, *, device: str = "cpu", progress: bool = True,
                   stop_after: int | None = None) -> TrainedDetector:
    """Train (or resume) a detector in ``run_dir``; returns the model at the best validation epoch.

    ``run_dir`` holds :data:`CHECKPOINT_NAME` after every epoch; when present at the start, training
    resumes from it (its spec and config must match). With no validation images the last epoch is kept.
    The model is trained, and returned, on ``device`` (``"cpu"``, ``"cuda"``); bit-exact resumption is
    promised on CPU only. ``stop_after``: stop once that many epochs are done (checkpoint written);
    the model returned is then the best so far.

    Under ``torchrun`` (:func:`graspsr_lib.common.distributed.context` active) the run is data parallel:
    ``config.batch_size`` is the global batch, every rank trains its slice under DDP with global batch
    norm statistics, rank 0 alone writes the checkpoint (the others wait for it), every rank resumes from
    the same file (``run_dir`` must be on a file system all ranks see) and the record holds the world size
    and backend. Every rank returns the same model (plain BatchNorm again).
    """
    if not train:
        raise ValueError("train: expected at least one training image")
    if stop_after is not None and (not isinstance(stop_after, int) or stop_after < 1):
        raise ValueError(f"stop_after: expected a positive number of epochs or None, got {stop_after!r}")
    ctx = context()
    run_dir = Path(run_dir)
    if ctx.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
    barrier(ctx)
    model = spec.build(config.seed).to(device)
    if config.channels_last:
        model = model.to(memory_format=torch.channels_last)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    val_samples = evaluation_samples(val, spec.input_size)
    history: list[dict[str, Any]] = []
    step_losses: list[float] = []
    best: dict[str, Any] = {"epoch": -1, "score": -math.inf, "state": None}
    start_epoch, elapsed = 0, 0.0
    checkpoint = run_dir / CHECKPOINT_NAME
    identity = {"spec": spec.as_dict(), "train_config": config.as_dict()}
    if checkpoint.is_file():
        state = load_plain_checkpoint(checkpoint, RESUME_KIND)
        if state["identity"] != identity:
            raise ValueError(f"{checkpoint}: a checkpoint of another run ({state['identity']}); expected "
                             f"{identity}; delete the folder to start again")
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        history, best, start_epoch, elapsed = state["history"], state["best"], state["epoch"] + 1, state["elapsed_s"]
        step_losses = list(state.get("step_losses", []))
    end_epoch = config.epochs if stop_after is None else min(config.epochs, stop_after)
    trained = wrap_model(model, ctx)
    for epoch in range(start_epoch, end_epoch):
        tic = time.perf_counter()
        row: dict[str, Any] = {"epoch": epoch + 1, "learning_rate": config.learning_rate_at(epoch)}
        columns, losses = _epoch(trained, optimizer, train, spec, config, epoch, progress, ctx)
        row.update(columns)
        step_losses += losses
        if val_samples:
            grasps = predict_top1(model, val_samples, spec.channels, bf16=config.bf16,
                                  channels_last=config.channels_last)
            scores, _ = accuracy(grasps, val_samples)
            row.update({f"val_{int(round(t * 100))}": v for t, v in scores.items()})
            score = scores[config.selection_jaccard]
        else:
            score = float(epoch)
        elapsed += time.perf_counter() - tic
        row["elapsed_s"] = elapsed
        history.append(row)
        if score > best["score"]:
            best = {"epoch": epoch + 1, "score": score,
                    "state": {k: v.detach().clone() for k, v in model.state_dict().items()}}
        if ctx.is_main:
            _save_state(checkpoint, identity, model, optimizer, history, best, epoch, elapsed, step_losses)
        barrier(ctx)
    model = unwrap(trained)
    if best["state"] is not None:
        model.load_state_dict(best["state"])
    model.eval()
    record = {**identity, "best_epoch": best["epoch"], "best_val_score": best["score"],
              "n_train": len(train), "n_val": len(val), "train_seconds": elapsed,
              "pretrained": model.pretrained is not None or spec.pretrained is not None, "device": device,
              "seed": int(config.seed), "distributed": ctx.record(), "epochs_done": len(history),
              "step_losses": step_losses}
    return TrainedDetector(model=model, history=pd.DataFrame(history), record=record)


def _save_state(path: Path, identity: dict[str, Any], model: GraspDetector, optimizer: torch.optim.Optimizer,
                history: list[dict[str, Any]], best: dict[str, Any], epoch: int, elapsed: float,
                step_losses: list[float]) -> None:
    """Write the resume checkpoint (a :data:`RESUME_KIND` checkpoint, atomically)."""
    save_plain_checkpoint(path, RESUME_KIND, {
        "identity": identity, "model": model.state_dict(), "optimizer": optimizer.state_dict(),
        "history": history, "best": best, "epoch": epoch, "elapsed_s": elapsed, "step_losses": step_losses})


def data_files(dataset: CornellDataset, indices: Sequence[int], role: str) -> dict[str, str]:
    """``{"<role>:<image id>/<file name>": sha256}`` of every file the images at ``indices`` are read from."""
    files: dict[str, str] = {}
    for i in indices:
        sample = dataset[int(i)]
        for path in sample_files(sample):
            files[f"{role}:{sample.image_id}/{path.name}"] = sha256_file(path)
    return files


def run_key(spec: DetectorSpec, config: TrainConfig, dataset: CornellDataset, train_indices: Sequence[int],
            val_indices: Sequence[int], *, device: str = "cpu") -> CacheKey:
    """The cache key (kind :data:`CACHE_KIND`) of a run: everything that decides its weights.

    Config: the spec (the ImageNet weights by file name), the training config, ``device`` and the ordered
    image ids of both parts (the order decides the epochs' draws); files: the sha256 of every file read,
    prefixed ``train:`` / ``val:`` (and ``pretrained:`` for the ImageNet weights); seeds; the code
    fingerprint of this module's import closure.
    """
    spec_dict = spec.as_dict()
    files = {**data_files(dataset, train_indices, "train"), **data_files(dataset, val_indices, "val")}
    if spec.pretrained is not None:
        weights = Path(spec.pretrained)
        if not weights.is_file():
            raise FileNotFoundError(f"DetectorSpec.pretrained: no weights file at {weights}")
        spec_dict["pretrained"] = weights.name
        files[f"pretrained:{weights.name}"] = sha256_file(weights)
    return make_key(CACHE_KIND, entries=[__name__], config={
        "spec": spec_dict, "train_config": config.as_dict(), "device": str(device),
        "train_images": [int(dataset[int(i)].image_id) for i in train_indices],
        "val_images": [int(dataset[int(i)].image_id) for i in val_indices],
    }, files=files, seeds={"seed": int(config.seed)})


def as_cache(cache_root: Cache | Path) -> Cache:
    """``cache_root`` as a :class:`~graspsr_lib.common.cache.Cache` (a path is the cache's root folder)."""
    return cache_root if isinstance(cache_root, Cache) else Cache(Path(cache_root))


def cached_detector(spec: DetectorSpec, config: TrainConfig, dataset: CornellDataset,
                    train_indices: Sequence[int], val_indices: Sequence[int], cache_root: Cache | Path, *,
                    images: dict[int, LoadedImage] | None = None, device: str = "cpu",
                    progress: bool = True) -> TrainedDetector:
    """Train once and keep the run in the model cache ``cache_root`` (a ``Cache`` or its root folder, e.g.
    ``paths.cache_dir()``); later calls with the same :func:`run_key` load it (``record["from_cache"]``).

    The entry ``<root>/detector/<key>/`` holds :data:`MODEL_NAME` (a detector checkpoint whose ``extra``
    holds the record and the key), :data:`RECORD_NAME` (record and history) and ``key.json``; the record
    carries ``key``, the short digest. ``images`` (position -> loaded image) avoids re-reading images shared
    by several runs. An unfinished run resumes from :data:`CHECKPOINT_NAME` in the key's work folder.
    Under ``torchrun`` (data parallel) rank 0 looks the key up and tells the others; on a miss every rank
    trains (rank 0 inside the cache's entry lock, the others in the same work folder, writing nothing),
    rank 0 publishes the entry and every rank returns the same model.
    """
    cache = as_cache(cache_root)
    key = run_key(spec, config, dataset, train_indices, val_indices, device=device)
    built: list[TrainedDetector] = []
    ctx = context()

    def take(indices: Sequence[int]) -> list[LoadedImage]:
        if images is None:
            return load_images(dataset, indices, depth=spec.channels == "rgd", progress=progress)
        return [images[int(i)] for i in indices]

    def train_in(work: Path) -> TrainedDetector:
        result = train_detector(spec, take(train_indices), take(val_indices), config, work, device=device,
                                progress=progress)
        record = {**result.record, "key": key.short, "from_cache": False}
        return TrainedDetector(model=result.model, history=result.history, record=record, key=key)

    def build(staged: Path, work: Path) -> None:
        result = train_in(work)
        save_checkpoint(result.model, staged / MODEL_NAME, extra={"record": result.record,
                                                                  "cache_key": key.as_record()})
        atomic_write_text(staged / RECORD_NAME, json.dumps({"record": result.record,
                                                            "history": result.history.to_dict("records")},
                                                           indent=1, default=float))
        built.append(result)

    if ctx.active:  # rank 0 owns the entry; the others train beside it in the key's work folder
        found = broadcast_object(cache.lookup(key) is not None if ctx.is_main else None, ctx)
        if not found:
            if ctx.is_main:
                cache.get_or_build(key, build)
            else:
                built.append(train_in(cache.work_dir(key)))
        barrier(ctx)
        if built:
            return built[0]
        entry = cache.entry_dir(key)
    else:
        entry, _ = cache.get_or_build(key, build)
        if built:
            return built[0]
    stored = json.loads((entry / RECORD_NAME).read_text())
    loaded = load_checkpoint(entry / MODEL_NAME)
    return TrainedDetector(model=loaded.model.to(device).eval(), history=pd.DataFrame(stored["history"]),
                           record={**stored["record"], "from_cache": True, "key": key.short}, key=key)
