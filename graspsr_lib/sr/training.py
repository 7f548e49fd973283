"""Training the Chapter III modules: L1 loss, Adam, step schedule, checkpoints, resume and a model cache.

Thesis Section 3.3: mini-batch 16, LR patch 48, 300 epochs with learning rate 1e-4 for epochs 1-100 and
1e-5 for epochs 101-300; re-training (fine-tuning a recycled module) at 1e-5 for 100 epochs. The authors'
code counts an "epoch" as 1000 batches (:data:`ITERATIONS_PER_EPOCH`), so the defaults of
:class:`TrainConfig` are 300,000 iterations with the rate dropping to 1e-5 at iteration 100,000. Adam
(betas 0.9/0.999, eps 1e-8) and L1 loss follow EDSR, on which the modules build.

Checkpoints (``checkpoint.pt`` in the work folder: model, optimizer, torch and numpy random states,
iteration, loss history; a :mod:`graspsr_lib.common.checkpoints` file of kind :data:`CHECKPOINT_KIND`,
read with ``weights_only=True``) are replaced atomically every ``checkpoint_every`` iterations and at the
end; :func:`train_module` resumes from one when present. All randomness of a run is the seeded weight
initialisation and the seeded :class:`numpy.random.Generator` of the patch sampler, so on CPU a run
interrupted and resumed ends with exactly the weights of an uninterrupted one (same machine and thread
count). Training runs with ``torch.use_deterministic_algorithms(True)`` (restored afterwards); on CUDA
with ``warn_only=True``, because some backward kernels used by EDSR-PP (adaptive pooling, bilinear
upsampling) have no deterministic CUDA version, so exact resume is only promised on CPU.

:func:`cached_module` and :func:`fine_tune` keep finished modules in the model cache
(:mod:`graspsr_lib.common.cache`) rooted at ``cache_root`` (default ``paths.cache_dir()/sr_modules``), in
``<cache_root>/sr_module/<digest[:16]>/`` (``weights.pt``, ``config.json``, ``history.csv``,
``module.json``, ``key.json``). The key (:func:`module_key`) hashes the configuration (less
:data:`EXECUTION_FIELDS`), the training data's fingerprint, the parent module's key (fine-tuning, the
recycling of thesis Fig. 3.1), the seed, the numerics packages' versions and the code fingerprint of
this module's import closure (networks, patches): a change of the training code makes new keys, never a
stale module. A module's ``fingerprint`` is its key's full sha256 digest.
"""
from __future__ import annotations

import contextlib
import csv
import dataclasses
import inspect
import io
import json
import shutil
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from tqdm import tqdm

from graspsr_lib import paths
from graspsr_lib.common import provenance
from graspsr_lib.common.atomic import atomic_write_text, atomic_write_with, replace_folder
from graspsr_lib.common.cache import DIGEST_CHARS, KEY_FILE, Cache, CacheKey, make_key
from graspsr_lib.common.checkpoints import CheckpointError, load_checkpoint, safe_load, save_checkpoint
from graspsr_lib.common.distributed import (
    DistContext,
    all_reduce_sum,
    barrier,
    broadcast_object,
    context,
    per_rank_batch,
    shard,
    unwrap,
    wrap_model,
)
from graspsr_lib.sr import metrics
from graspsr_lib.sr.networks import NETWORKS, build_network, count_parameters
from graspsr_lib.sr.patches import DEFAULT_PATCH, ImagePair, PatchSampler, pairs_fingerprint

MODULE_KIND = "sr_module"
"""Cache kind of a trained SR module (also recorded as ``kind`` in its ``module.json``)."""
TRAINING_ENTRY = "graspsr_lib.sr.training"
#: Where the training pairs of every module are made (by name only: it imports this module). Its code is
#: part of every module key, so a change in how pairs are made (degradations, registration, resize,
#: pyramid levels) makes every module stale, in ``graspsr cache ls`` too.
PAIRS_ENTRY = "graspsr_lib.sr.embsr"
"""The module whose import closure (networks, patches, ...) is the code fingerprint of every SR module."""
CHECKPOINT_KIND = "sr_module_resume"
"""``kind`` of the resumable training checkpoint (:mod:`graspsr_lib.common.checkpoints`)."""
DEFAULT_CACHE_FOLDER = "sr_modules"
"""``cache_root`` defaults to ``paths.cache_dir()/sr_modules``."""

ITERATIONS_PER_EPOCH = 1000
"""Batches per "epoch" in the authors' code; the thesis's epoch counts are in these units."""

CHECKPOINT_FILE = "checkpoint.pt"
MODULE_FILE = "module.json"
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "weights.pt"
HISTORY_FILE = "history.csv"
VALIDATION_FILE = "validation.csv"

EXECUTION_FIELDS: tuple[str, ...] = ("threads", "checkpoint_every")
"""Config fields that do not define the trained module and are left out of its fingerprint."""

PROGRESS_MININTERVAL_S = 10.0
"""Seconds between progress-bar refreshes (one log line each under papermill)."""

Progress = Callable[[int, float], None]


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines one module's training run (thesis Section 3.3 by default).

    ``network``/``network_kwargs``: a builder of :data:`graspsr_lib.sr.networks.NETWORKS` and its keyword
    arguments; ``scale`` is passed to builders that take one (EDSR, EDSR-PP) and must be 1 for the others.
    ``iterations`` counts batches (``ITERATIONS_PER_EPOCH`` per thesis epoch). ``lr_milestones``:
    ``(iteration, lr)`` pairs, the rate from that 0-based iteration on; before the first, ``lr``.
    ``bf16``: bfloat16 autocast of the forward pass (loss in float32). ``threads``: torch CPU threads
    (``None`` leaves the setting). ``checkpoint_every``: iterations between checkpoints.
    ``channels_last``: train in the channels-last memory format (faster convolutions on CPUs; the
    weights saved are the same tensors).

    Validation (the convergence check of :func:`convergence_of`): with ``validation_images = k > 0`` the
    **last k pairs** given to :func:`train_module` are held apart (never sampled for training) and the
    network's RGB PSNR on their centred crops of at most ``validation_crop_px`` input pixels is measured
    before the first iteration, every ``validate_every`` iterations and after the last
    (:attr:`TrainedModule.validation`). The pair builders keep the image order of their training set,
    and :func:`graspsr_lib.sr.experiments.load_sr_data` puts the held-apart images last.
    ``keep_best`` (needs validation): the module keeps the weights of its best validation point (the
    earliest of equal values; :attr:`TrainedModule.selected_iteration`), not those of the last
    iteration; the curve recorded is the whole run's. The selection uses the held-apart training-side
    images only, never evaluation images.
    """

    network: str
    network_kwargs: Mapping[str, Any] = field(default_factory=dict)
    scale: int = 2
    batch_size: int = 16
    patch: int = DEFAULT_PATCH
    iterations: int = 300 * ITERATIONS_PER_EPOCH
    lr: float = 1e-4
    lr_milestones: tuple[tuple[int, float], ...] = ((100 * ITERATIONS_PER_EPOCH, 1e-5),)
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    loss: Literal["l1"] = "l1"
    augment: bool = True
    seed: int = 0
    bf16: bool = False
    threads: int | None = None
    checkpoint_every: int = ITERATIONS_PER_EPOCH
    channels_last: bool = False
    validation_images: int = 0
    validate_every: int = 0
    validation_crop_px: int = 96
    keep_best: bool = False

    def __post_init__(self) -> None:
        if self.network not in NETWORKS:
            raise ValueError(f"network must be one of {sorted(NETWORKS)}, got {self.network!r}")
        if "scale" in self.network_kwargs:
            raise ValueError("network_kwargs must not hold 'scale': set TrainConfig.scale instead")
        for name in ("scale", "batch_size", "patch", "iterations", "checkpoint_every"):
            _check_positive_int(name, getattr(self, name))
        if self.threads is not None:
            _check_positive_int("threads", self.threads)
        for name in ("validation_images", "validate_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
        if self.validation_images and not self.validate_every:
            raise ValueError("validate_every must be >= 1 when validation_images > 0")
        _check_positive_int("validation_crop_px", self.validation_crop_px)
        if not isinstance(self.keep_best, bool):
            raise ValueError(f"keep_best must be a bool, got {self.keep_best!r}")
        if self.keep_best and not self.validation_images:
            raise ValueError("keep_best needs validation_images >= 1 (the best point is chosen on them)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.loss != "l1":
            raise ValueError(f"loss must be 'l1' (the EDSR family's loss), got {self.loss!r}")
        milestones = tuple((int(i), float(r)) for i, r in self.lr_milestones)
        if any(i < 1 for i, _ in milestones) or [i for i, _ in milestones] != sorted({i for i, _ in milestones}):
            raise ValueError(f"lr_milestones must have strictly increasing iterations >= 1, got {milestones}")
        if any(r <= 0 for _, r in milestones) or self.lr <= 0:
            raise ValueError(f"learning rates must be positive, got lr={self.lr} and milestones {milestones}")
        if len(self.betas) != 2 or not all(0.0 <= b < 1.0 for b in self.betas) or self.eps <= 0:
            raise ValueError(f"Adam needs two betas in [0, 1) and eps > 0, got {self.betas} and {self.eps}")
        object.__setattr__(self, "network_kwargs", json.loads(json.dumps(dict(self.network_kwargs))))
        object.__setattr__(self, "lr_milestones", milestones)
        object.__setattr__(self, "betas", (float(self.betas[0]), float(self.betas[1])))
        object.__setattr__(self, "lr", float(self.lr))
        object.__setattr__(self, "eps", float(self.eps))

    def lr_at(self, iteration: int) -> float:
        """Learning rate of the 0-based ``iteration``."""
        rate = self.lr
        for start, milestone_rate in self.lr_milestones:
            if iteration >= start:
                rate = milestone_rate
        return rate

    def as_dict(self) -> dict[str, Any]:
        """All fields as JSON-ready values (tuples become lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> TrainConfig:
        """Inverse of :meth:`as_dict`; unknown keys raise ``TypeError`` naming them."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise TypeError(f"unknown TrainConfig field(s) {unknown}: expected some of {sorted(known)}")
        converted = dict(values)
        if "lr_milestones" in converted:
            converted["lr_milestones"] = tuple(tuple(m) for m in converted["lr_milestones"])
        if "betas" in converted:
            converted["betas"] = tuple(converted["betas"])
        return cls(**converted)

    def identity(self) -> dict[str, Any]:
        """The fields that define the trained module: :meth:`as_dict` less :data:`EXECUTION_FIELDS`."""
        return {k: v for k, v in self.as_dict().items() if k not in EXECUTION_FIELDS}

    def fingerprint(self, data_fingerprint: str, *, parent: str | None = None) -> str:
        """The 64 hex digits of :func:`module_key` (config, data, parent, seed, packages, code)."""
        return module_key(self, data_fingerprint, parent=parent).digest


def module_key(config: TrainConfig, data_fingerprint: str, parent: str | None = None) -> CacheKey:
    """The cache key of the module ``config`` trains on the pairs of ``data_fingerprint``.

    ``parent``: the key digest (``TrainedModule.fingerprint``) of the module fine-tuning starts from.
    Kind :data:`MODULE_KIND`; entries ``[TRAINING_ENTRY, PAIRS_ENTRY]``; config :meth:`TrainConfig.identity`; files
    ``{"pairs": data_fingerprint}``; seeds ``{"seed": config.seed}``; parents ``{"parent": parent}``.
    """
    if not isinstance(data_fingerprint, str) or not data_fingerprint:
        raise ValueError(f"data_fingerprint must be a non-empty string, got {data_fingerprint!r}")
    if parent is not None and (not isinstance(parent, str) or not parent):
        raise ValueError(f"parent must be a module fingerprint (non-empty string) or None, got {parent!r}")
    return make_key(MODULE_KIND, entries=[TRAINING_ENTRY, PAIRS_ENTRY], config=config.identity(),
                    files={"pairs": data_fingerprint}, seeds={"seed": config.seed},
                    parents={"parent": parent} if parent is not None else {})


def module_folder(cache_root: Path | None, fingerprint: str) -> Path:
    """Where the cached module of key digest ``fingerprint`` lives under ``cache_root`` (see module doc)."""
    return _modules_cache(cache_root).root / MODULE_KIND / fingerprint[:DIGEST_CHARS]


@dataclass
class TrainedModule:
    """A trained (or partly trained) module: the model in eval mode and how it was made.

    ``history``: L1 loss of each iteration done, in order. ``wall_time_s``: training time summed over
    resumed sessions. ``path``: its cache folder, when it was saved. ``key_record``: its cache key as
    written to ``key.json`` (:meth:`CacheKey.as_record`), when known (``None`` for folders without one).
    ``distributed``: ``{"world_size", "backend"}`` of the run that trained it (``None`` when not recorded).
    ``validation``: ``[(iterations done, PSNR dB), ...]``; ``selected_iteration``: the validation point
    whose weights the model holds under ``config.keep_best`` (``None``: the last iteration's weights).
    """

    model: nn.Module
    config: TrainConfig
    fingerprint: str
    data_fingerprint: str
    history: list[float]
    wall_time_s: float
    iterations_done: int
    parent_fingerprint: str | None = None
    path: Path | None = None
    key_record: dict[str, Any] | None = None
    distributed: dict[str, Any] | None = None
    validation: list[tuple[int, float]] = field(default_factory=list)
    selected_iteration: int | None = None

    @property
    def complete(self) -> bool:
        """Whether all ``config.iterations`` were run."""
        return self.iterations_done == self.config.iterations

    @property
    def convergence(self) -> Convergence | None:
        """:func:`convergence_of` this module's validation curve (``None`` without one)."""
        return convergence_of(self.validation, self.config.iterations)


CONVERGENCE_MIN_GAIN_DB = 0.05
"""A module has converged when its validation PSNR gains less than this over the last quarter."""

CONVERGENCE_RULE = (
    "converged = validation PSNR (RGB, held-apart training-side images, never evaluation images) gains "
    f"less than {CONVERGENCE_MIN_GAIN_DB} dB over the last quarter of the iterations (best value after 3/4 "
    "of the iterations minus the best value up to 3/4)"
)
"""The rule of :func:`convergence_of`, printed with the tables that use it."""


@dataclass(frozen=True)
class Convergence:
    """Outcome of :data:`CONVERGENCE_RULE` on one validation curve (PSNR in dB)."""

    converged: bool
    gain_db: float
    final_db: float
    rule: str = CONVERGENCE_RULE


def convergence_of(validation: Sequence[tuple[int, float]], iterations: int) -> Convergence | None:
    """Apply :data:`CONVERGENCE_RULE` to ``validation`` = ``[(iterations done, PSNR dB), ...]`` of a run of
    ``iterations``; ``None`` when the curve has no point at or before 3/4 of the run and one after it
    (no curve recorded, or too few points to judge).

    The gain is that of the best value so far (the weights ``keep_best`` keeps): the best point after 3/4
    minus the best point up to 3/4. Comparing with the single point at 3/4 instead would call a plateau
    "rising" whenever that one point dips by validation noise (the best of several noisy points exceeds
    one of them by about the noise's spread: on two validation images, 0.05-0.1 dB).
    """
    quarter = 0.75 * iterations
    before = [v for i, v in validation if i <= quarter]
    after = [v for i, v in validation if i > quarter]
    if not before or not after:
        return None
    gain = max(after) - max(before)
    return Convergence(converged=gain < CONVERGENCE_MIN_GAIN_DB, gain_db=float(gain),
                       final_db=float(validation[-1][1]))


def build_module_network(config: TrainConfig) -> nn.Module:
    """The untrained network of ``config`` (``scale`` passed to builders that take one)."""
    kwargs = dict(config.network_kwargs)
    if "scale" in inspect.signature(NETWORKS[config.network]).parameters:
        kwargs["scale"] = config.scale
    elif config.scale != 1:
        raise ValueError(
            f"network {config.network!r} keeps the input size: its pairs must have scale 1, "
            f"got scale={config.scale}"
        )
    return build_network(config.network, **kwargs)


def train_module(
    config: TrainConfig,
    pairs: Sequence[ImagePair],
    *,
    workdir: Path,
    progress: bool = True,
    data_fingerprint: str | None = None,
    init: TrainedModule | None = None,
    names: Sequence[str] | None = None,
    stop_after: int | None = None,
    callback: Progress | None = None,
    device: str | torch.device = "cpu",
) -> TrainedModule:
    """Train (or resume training) one module on ``pairs`` (uint8 ``(lr, target)``, see :mod:`.patches`).

    ``workdir`` holds ``checkpoint.pt``; a checkpoint of another fingerprint there is an error, and so is
    a file that is not a plain-data checkpoint of kind :data:`CHECKPOINT_KIND` (refused naming it, never run).
    ``data_fingerprint`` defaults to :func:`~graspsr_lib.sr.patches.pairs_fingerprint`. ``init``: a
    finished module whose weights start this run (fine-tuning; the optimizer starts fresh).
    ``stop_after``: stop once that many iterations are done (a checkpoint is written), returning an
    incomplete module. ``callback(iterations_done, loss)`` runs after each iteration (and its
    checkpoint); an exception from it interrupts the run. Returns the model in eval mode.

    Under ``torchrun`` (:func:`graspsr_lib.common.distributed.context` active) the run is data parallel:
    ``config.batch_size`` is the global batch (divisible by the world size, else ``ValueError``); every
    rank draws the same global batch from the same seeded generator and trains its
    :func:`~graspsr_lib.common.distributed.shard` under DDP (global batch-norm statistics), so the losses
    and weights are the one-process run's to float rounding; rank 0 alone writes the checkpoint (the
    others wait), every rank resumes from the same file, and the module's record holds world size and
    backend (not its key: see :mod:`graspsr_lib.grasp.training`'s note on equivalence).
    """
    device = torch.device(device)
    ctx = context()
    per_rank_batch(config.batch_size, ctx, what="TrainConfig.batch_size")
    pairs = list(pairs)
    data_fp = data_fingerprint if data_fingerprint is not None else pairs_fingerprint(pairs)
    held = config.validation_images
    if held and len(pairs) <= held:
        raise ValueError(
            f"TrainConfig.validation_images={held} holds apart every one of the {len(pairs)} training pairs; "
            f"expected more pairs than held-apart images"
        )
    training_pairs = pairs[: len(pairs) - held]
    if names is not None and held:
        names = list(names)[: len(pairs) - held]
    crops = [_validation_crop(lr, target, config) for lr, target in pairs[len(pairs) - held:]]
    sampler = PatchSampler(training_pairs, scale=config.scale, patch=config.patch, augment=config.augment,
                           names=names)
    parent = init.fingerprint if init is not None else None
    key = module_key(config, data_fp, parent=parent)
    fingerprint = key.digest
    if stop_after is not None:
        _check_positive_int("stop_after", stop_after)
    end = config.iterations if stop_after is None else min(stop_after, config.iterations)
    checkpoint_path = Path(workdir) / CHECKPOINT_FILE
    if ctx.is_main:
        Path(workdir).mkdir(parents=True, exist_ok=True)
    barrier(ctx)
    with _training_environment(config, device):
        torch.manual_seed(config.seed)
        model = build_module_network(config).to(device)
        if init is not None:
            _check_init(init, config)
            model.load_state_dict(init.model.state_dict())
        if config.channels_last:
            model = model.to(memory_format=torch.channels_last)
        optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, betas=config.betas, eps=config.eps)
        rng = np.random.default_rng(config.seed)
        history: list[float] = []
        validation: list[tuple[int, float]] = []
        best: dict[str, Any] = {}  # keep_best: {"iteration", "psnr_db", "state"} of the best validation point
        wall_before = 0.0
        if checkpoint_path.is_file():
            state = _load_checkpoint(checkpoint_path, fingerprint, config)
            model.load_state_dict(state["model"])
            optimizer.load_state_dict(state["optimizer"])
            torch.set_rng_state(state["torch_rng"])
            rng.bit_generator.state = json.loads(state["numpy_rng"])
            history = state["history"].tolist()
            validation = [(int(i), float(v)) for i, v in state["validation"].tolist()]
            if config.keep_best and "best_model" in state:
                best = {"iteration": int(state["best_iteration"]), "psnr_db": float(state["best_psnr_db"]),
                        "state": state["best_model"]}
            wall_before = float(state["wall_time_s"])
        start = len(history)
        session_start = time.perf_counter()

        def save() -> None:
            if not ctx.is_main:
                barrier(ctx)
                return
            save_checkpoint(
                checkpoint_path,
                CHECKPOINT_KIND,
                {
                    "fingerprint": fingerprint,
                    "iteration": len(history),
                    "model": model.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "torch_rng": torch.get_rng_state(),
                    "numpy_rng": json.dumps(rng.bit_generator.state),
                    "history": torch.tensor(history, dtype=torch.float64),
                    "validation": torch.tensor(validation, dtype=torch.float64).reshape(-1, 2),
                    "wall_time_s": wall_before + time.perf_counter() - session_start,
                    **({"best_model": best["state"], "best_iteration": best["iteration"],
                        "best_psnr_db": best["psnr_db"]} if best else {}),
                },
            )
            barrier(ctx)

        trained = wrap_model(model, ctx)
        trained.train()
        bar = tqdm(
            total=config.iterations, initial=start, desc=f"{config.network} x{config.scale}", unit="it",
            mininterval=PROGRESS_MININTERVAL_S, disable=not progress or not ctx.is_main,
        )
        def validate(done: int) -> None:
            if crops and (not validation or validation[-1][0] != done):
                value = _validation_psnr(model, crops, config, device)
                validation.append((done, value))
                if config.keep_best and (not best or value > best["psnr_db"]):
                    best.update(iteration=done, psnr_db=value,
                                state={k: v.detach().cpu().clone() for k, v in model.state_dict().items()})
                model.train()

        try:
            if start == 0:
                validate(0)
            for iteration in range(start, end):
                loss = _train_step(trained, optimizer, sampler, rng, config, iteration, device, ctx)
                history.append(loss)
                done = iteration + 1
                if config.validate_every and (done % config.validate_every == 0 or done == config.iterations):
                    validate(done)
                if done % config.checkpoint_every == 0 or done == end:
                    save()
                bar.update()
                bar.set_postfix(loss=f"{loss:.4f}", refresh=False)
                if callback is not None:
                    callback(done, loss)
        finally:
            bar.close()
            unwrap(trained)
        selected = None
        if config.keep_best and best and len(history) == config.iterations:
            model.load_state_dict(best["state"])
            selected = int(best["iteration"])
        model.eval()
        return TrainedModule(
            model=model,
            config=config,
            fingerprint=fingerprint,
            data_fingerprint=data_fp,
            history=history,
            wall_time_s=wall_before + time.perf_counter() - session_start,
            iterations_done=len(history),
            parent_fingerprint=parent,
            key_record=key.as_record(),
            distributed=ctx.record(),
            validation=validation,
            selected_iteration=selected,
        )


def cached_module(
    config: TrainConfig,
    pairs: Sequence[ImagePair] | Callable[[], Sequence[ImagePair]],
    data_fingerprint: str,
    *,
    cache_root: Path | None = None,
    progress: bool = True,
    device: str | torch.device = "cpu",
) -> TrainedModule:
    """The module of ``config`` trained on ``pairs``: loaded from the cache, or trained and cached.

    ``pairs`` may be a zero-argument function returning the pairs, called only when training is needed.
    ``cache_root`` defaults to ``paths.cache_dir()/sr_modules``; the module lives in
    ``<cache_root>/sr_module/<fingerprint[:16]>/`` (:func:`module_folder`), and an interrupted training
    resumes from the checkpoint in the key's work folder ``<cache_root>/sr_module/.<fingerprint[:16]>.work/``.
    Two processes asking for one module at once train it once: the second waits, then loads it.
    """
    return _cached(config, pairs, data_fingerprint, None, cache_root=cache_root, progress=progress, device=device)


def fine_tune(
    parent: TrainedModule,
    pairs: Sequence[ImagePair] | Callable[[], Sequence[ImagePair]],
    data_fingerprint: str,
    *,
    lr: float = 1e-5,
    iterations: int = 100 * ITERATIONS_PER_EPOCH,
    cache_root: Path | None = None,
    progress: bool = True,
    device: str | torch.device = "cpu",
    **changes: Any,
) -> TrainedModule:
    """Recycle ``parent`` (thesis Fig. 3.1): continue from its weights on new pairs, cached like
    :func:`cached_module`.

    Defaults are the thesis's re-training, 1e-5 for 100 epochs, at a constant rate
    (``lr_milestones=()`` unless given in ``changes``); ``changes`` may set other :class:`TrainConfig`
    fields except the network, its arguments and the scale. The fingerprint includes the parent's.
    """
    if not parent.complete:
        raise ValueError(
            f"fine_tune: parent {parent.fingerprint[:12]} ran {parent.iterations_done} of "
            f"{parent.config.iterations} iterations; finish it first"
        )
    fixed = sorted({"network", "network_kwargs", "scale"} & set(changes))
    if fixed:
        raise ValueError(f"fine_tune keeps the parent's architecture: {fixed} cannot change")
    config = dataclasses.replace(
        parent.config, lr=lr, iterations=iterations, **{"lr_milestones": (), **changes}
    )
    return _cached(
        config, pairs, data_fingerprint, parent, cache_root=cache_root, progress=progress, device=device
    )


def save_module(module: TrainedModule, folder: Path) -> Path:
    """Write ``module`` to ``folder`` (replaced as a whole): weights, config, history, metadata and, when
    known, its cache key (``key.json``)."""
    folder = Path(folder)
    staged = folder.with_name(f".{folder.name}.staging")
    if staged.exists():
        shutil.rmtree(staged)
    staged.mkdir(parents=True)
    write_module_files(module, staged)
    if module.key_record is not None:
        atomic_write_text(staged / KEY_FILE, json.dumps(module.key_record, indent=1, sort_keys=True) + "\n")
    replace_folder(staged, folder)
    module.path = folder
    return folder


def write_module_files(module: TrainedModule, folder: Path) -> None:
    """The files of a saved module in ``folder`` (an existing, staged folder): ``weights.pt`` (the
    state dict, CPU tensors only), ``config.json``, ``history.csv`` and ``module.json`` (kind
    :data:`MODULE_KIND`, fingerprints, iterations, time, loss, provenance)."""
    folder = Path(folder)
    state = {k: v.detach().cpu() for k, v in module.model.state_dict().items()}
    atomic_write_with(folder / WEIGHTS_FILE, lambda handle: torch.save(state, handle))
    atomic_write_text(folder / CONFIG_FILE, json.dumps(module.config.as_dict(), indent=2, sort_keys=True) + "\n")
    atomic_write_text(folder / HISTORY_FILE, _history_csv(module.history, module.config))
    atomic_write_text(folder / VALIDATION_FILE, "iterations,psnr_db\n" + "".join(
        f"{i},{v!r}\n" for i, v in module.validation))
    metadata = {
        "kind": MODULE_KIND,
        "fingerprint": module.fingerprint,
        "data_fingerprint": module.data_fingerprint,
        "parent_fingerprint": module.parent_fingerprint,
        "iterations_done": module.iterations_done,
        "wall_time_s": module.wall_time_s,
        "final_loss": module.history[-1] if module.history else None,
        "seed": module.config.seed,
        "distributed": module.distributed,
        "selected_iteration": module.selected_iteration,
        "parameters": count_parameters(module.model),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "git": provenance.git_state(),
        "packages": provenance.package_versions(("torch", "numpy")),
        "machine": provenance.machine(),
    }
    atomic_write_text(folder / MODULE_FILE, json.dumps(metadata, indent=2, sort_keys=True) + "\n")


def load_module(path: Path, *, device: str | torch.device = "cpu") -> TrainedModule:
    """Load a module folder written by :func:`save_module`; the model is in eval mode on ``device``.

    ``weights.pt`` is read with ``weights_only=True``: a file that is truncated, corrupt, not a torch file,
    a pickle holding code (never run) or not a state dict of tensors raises
    :class:`~graspsr_lib.common.checkpoints.CheckpointError` naming it. A ``module.json`` of another kind
    than :data:`MODULE_KIND` is refused (folders written before kinds were recorded have none and load).
    """
    folder = Path(path)
    missing = [n for n in (MODULE_FILE, CONFIG_FILE, WEIGHTS_FILE, HISTORY_FILE) if not (folder / n).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder} is not a saved SR module: missing {missing}")
    metadata = _read_json(folder / MODULE_FILE, "an SR module record")
    kind = metadata.get("kind", MODULE_KIND)
    if kind != MODULE_KIND:
        raise ValueError(f"{folder / MODULE_FILE}: a {kind!r} folder; expected a {MODULE_KIND!r} module")
    config = TrainConfig.from_dict(_read_json(folder / CONFIG_FILE, "a TrainConfig record"))
    model = build_module_network(config)
    try:
        model.load_state_dict(load_weights(folder / WEIGHTS_FILE))
    except RuntimeError as error:
        raise ValueError(
            f"{folder / WEIGHTS_FILE} does not fit the network of {folder / CONFIG_FILE}: {error}"
        ) from None
    with open(folder / HISTORY_FILE, newline="") as handle:
        history = [float(row["loss"]) for row in csv.DictReader(handle)]
    key_file = folder / KEY_FILE
    key_record = _read_json(key_file, "a cache key record") if key_file.is_file() else None
    validation: list[tuple[int, float]] = []
    if (folder / VALIDATION_FILE).is_file():
        with open(folder / VALIDATION_FILE, newline="") as handle:
            validation = [(int(row["iterations"]), float(row["psnr_db"])) for row in csv.DictReader(handle)]
    return TrainedModule(
        model=model.to(device).eval(),
        config=config,
        fingerprint=metadata["fingerprint"],
        data_fingerprint=metadata["data_fingerprint"],
        history=history,
        wall_time_s=float(metadata["wall_time_s"]),
        iterations_done=int(metadata["iterations_done"]),
        parent_fingerprint=metadata["parent_fingerprint"],
        path=folder,
        key_record=key_record,
        distributed=metadata.get("distributed"),
        validation=validation,
        selected_iteration=metadata.get("selected_iteration"),
    )


def load_weights(path: Path) -> dict[str, torch.Tensor]:
    """The state dict in ``weights.pt`` (``{name: tensor}``), read with ``weights_only=True`` on the CPU.

    Raises:
        CheckpointError: naming ``path``, for a missing, truncated, corrupt or foreign file, a pickle that
            holds code or objects (refused before anything runs), or content that is not a state dict.
    """
    expected = "an SR module state dict ({parameter name: tensor}) written by torch.save"
    state = safe_load(Path(path), expected)
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise CheckpointError(f"{path}: holds a {type(state).__name__}, not {{parameter name: tensor}}; "
                              f"expected {expected}")
    return state


def _modules_cache(cache_root: Path | None) -> Cache:
    """The module cache at ``cache_root`` (default ``paths.cache_dir()/sr_modules``)."""
    return Cache(Path(cache_root) if cache_root is not None else paths.cache_dir() / DEFAULT_CACHE_FOLDER)


def _cached(
    config: TrainConfig,
    pairs: Sequence[ImagePair] | Callable[[], Sequence[ImagePair]],
    data_fingerprint: str,
    parent: TrainedModule | None,
    *,
    cache_root: Path | None,
    progress: bool,
    device: str | torch.device,
) -> TrainedModule:
    cache = _modules_cache(cache_root)
    key = module_key(config, data_fingerprint, parent=parent.fingerprint if parent else None)
    trained: list[TrainedModule] = []

    def build(staged: Path, work: Path) -> None:
        module = train_module(
            config,
            pairs() if callable(pairs) else pairs,
            workdir=work,
            progress=progress,
            data_fingerprint=data_fingerprint,
            init=parent,
            device=device,
        )
        write_module_files(module, staged)
        trained.append(module)

    ctx = context()
    if ctx.active:  # rank 0 owns the entry; the others train beside it in the key's work folder
        found = broadcast_object(cache.lookup(key) is not None if ctx.is_main else None, ctx)
        folder, built = cache.entry_dir(key), False
        if not found:
            if ctx.is_main:
                folder, built = cache.get_or_build(key, build)
            else:
                module = train_module(config, pairs() if callable(pairs) else pairs, workdir=cache.work_dir(key),
                                      progress=False, data_fingerprint=data_fingerprint, init=parent, device=device)
                trained.append(module)
                built = True
        barrier(ctx)
    else:
        folder, built = cache.get_or_build(key, build)
    if not built:
        return load_module(folder, device=device)
    module = trained[0]
    module.path = folder
    return module


def _train_step(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    sampler: PatchSampler,
    rng: np.random.Generator,
    config: TrainConfig,
    iteration: int,
    device: torch.device,
    ctx: DistContext,
) -> float:
    """One Adam step on one sampled batch at the scheduled rate; returns the global batch's L1 loss.

    Every rank draws the whole global batch ``(batch_size, 3, p, p)`` from ``rng`` (so the generator
    stays the same on every rank) and trains on its :func:`~graspsr_lib.common.distributed.shard`; with
    equal slices the DDP-averaged gradient of the slice means is that of the global mean.
    """
    for group in optimizer.param_groups:
        group["lr"] = config.lr_at(iteration)
    part = shard(config.batch_size, ctx.rank, ctx.world_size)
    lr_batch, target_batch = (t[part].to(device) for t in sampler.sample(config.batch_size, rng))
    if config.channels_last:
        lr_batch = lr_batch.contiguous(memory_format=torch.channels_last)
    with torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=config.bf16):
        output = model(lr_batch)
    if output.shape != target_batch.shape:
        raise ValueError(
            f"network {config.network!r} maps LR patches {tuple(lr_batch.shape)} to {tuple(output.shape)}, "
            f"but the targets are {tuple(target_batch.shape)} (scale {config.scale})"
        )
    loss = F.l1_loss(output.float(), target_batch)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return all_reduce_sum(float(loss.item()), ctx, device) / ctx.world_size


def _validation_crop(lr: np.ndarray, target: np.ndarray, config: TrainConfig) -> tuple[Tensor, np.ndarray]:
    """Centred crop of one held-apart pair: the input ``(1, 3, c, c)`` float in [0, 1] (``c`` at most
    ``config.validation_crop_px``) and the target crop, uint8 ``(s c, s c, 3)``."""
    c = min(config.validation_crop_px, lr.shape[0], lr.shape[1])
    y, x = (lr.shape[0] - c) // 2, (lr.shape[1] - c) // 2
    s = target.shape[0] // lr.shape[0]
    lr_crop = torch.from_numpy(np.ascontiguousarray(lr[y:y + c, x:x + c].transpose(2, 0, 1))).float().div(255.0)
    return lr_crop[None], target[s * y:s * (y + c), s * x:s * (x + c)]


def _validation_psnr(model: nn.Module, crops: Sequence[tuple[Tensor, np.ndarray]], config: TrainConfig,
                     device: torch.device) -> float:
    """Mean RGB PSNR (dB) of ``model`` on the validation crops, by :mod:`graspsr_lib.sr.metrics`: outputs
    clipped and rounded to 8 bit (:func:`~graspsr_lib.sr.metrics.quantize_8bit`), ``scale + 6`` pixels
    shaved (the DIV2K convention; at most a quarter of a tiny crop), in the training precision."""
    model.eval()
    shave = (config.scale if config.scale > 1 else 0) + 6
    values = []
    with torch.no_grad(), torch.autocast(device_type=device.type, dtype=torch.bfloat16, enabled=config.bf16):
        for lr_crop, target in crops:
            x = lr_crop.to(device)
            if config.channels_last:
                x = x.contiguous(memory_format=torch.channels_last)
            out = model(x).float()[0].permute(1, 2, 0).cpu().numpy()
            value = metrics.psnr(metrics.quantize_8bit(out * 255.0), target, channel="rgb",
                                 shave=min(shave, min(target.shape[:2]) // 4))
            values.append(min(value, MAX_VALIDATION_PSNR_DB))
    return float(np.mean(values))


MAX_VALIDATION_PSNR_DB = 120.0
"""A validation crop reproduced exactly counts as this PSNR (dB) in the mean (``psnr`` gives ``inf``)."""


@contextlib.contextmanager
def _training_environment(config: TrainConfig, device: torch.device) -> Iterator[None]:
    """Forked torch RNG, deterministic algorithms and ``config.threads``, all restored on exit."""
    deterministic = torch.are_deterministic_algorithms_enabled()
    warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    threads = torch.get_num_threads()
    devices: list[int] = []
    if device.type == "cuda":
        devices = [device.index if device.index is not None else torch.cuda.current_device()]
    with torch.random.fork_rng(devices=devices):
        try:
            torch.use_deterministic_algorithms(True, warn_only=device.type != "cpu")
            if config.threads is not None:
                torch.set_num_threads(config.threads)
            yield
        finally:
            torch.use_deterministic_algorithms(deterministic, warn_only=warn_only)
            torch.set_num_threads(threads)


def _check_init(init: TrainedModule, config: TrainConfig) -> None:
    same = (init.config.network, init.config.network_kwargs, init.config.scale) == (
        config.network, config.network_kwargs, config.scale
    )
    if not same:
        raise ValueError(
            f"init module {init.fingerprint[:12]} is {init.config.network} {init.config.network_kwargs} "
            f"x{init.config.scale}, not {config.network} {config.network_kwargs} x{config.scale}"
        )


def _load_checkpoint(path: Path, fingerprint: str, config: TrainConfig) -> dict[str, Any]:
    """The resume checkpoint at ``path``, checked to be of the module ``fingerprint`` and within
    ``config.iterations`` (:class:`CheckpointError` naming the file for anything else)."""
    state = load_checkpoint(path, CHECKPOINT_KIND)
    if state.get("fingerprint") != fingerprint:
        raise ValueError(
            f"{path} is a checkpoint of module {state.get('fingerprint')}, not of {fingerprint}: "
            "use another workdir or delete it"
        )
    if int(state["iteration"]) > config.iterations:
        raise ValueError(
            f"{path} is at iteration {state['iteration']}, past config.iterations={config.iterations}"
        )
    return state


def _read_json(path: Path, expected: str) -> dict[str, Any]:
    """The JSON object in ``path``; ``ValueError`` naming the file and ``expected`` otherwise."""
    try:
        value = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{path}: unreadable ({error}); expected {expected} in JSON") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: a JSON {type(value).__name__}; expected {expected} (an object)")
    return value


def _history_csv(history: Sequence[float], config: TrainConfig) -> str:
    """``iteration,lr,loss`` rows, iteration 1-based."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["iteration", "lr", "loss"])
    for index, loss in enumerate(history):
        writer.writerow([index + 1, repr(config.lr_at(index)), repr(loss)])
    return out.getvalue()


def _check_positive_int(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
