"""Training the Chapter III modules: L1 loss, Adam, step schedule, checkpoints, resume and a model cache.

Thesis Section 3.3: mini-batch 16, LR patch 48, 300 epochs with learning rate 1e-4 for epochs 1-100 and
1e-5 for epochs 101-300; re-training (fine-tuning a recycled module) at 1e-5 for 100 epochs. The authors'
code counts an "epoch" as 1000 batches (:data:`ITERATIONS_PER_EPOCH`), so the defaults of
:class:`TrainConfig` are 300,000 iterations with the rate dropping to 1e-5 at iteration 100,000. Adam
(betas 0.9/0.999, eps 1e-8) and L1 loss follow EDSR, on which the modules build.

Checkpoints (``checkpoint.pt`` in the work folder: model, optimizer, torch and numpy random states,
iteration, loss history) are replaced atomically every ``checkpoint_every`` iterations and at the end;
:func:`train_module` resumes from one when present. All randomness of a run is the seeded weight
initialisation and the seeded :class:`numpy.random.Generator` of the patch sampler, so on CPU a run
interrupted and resumed ends with exactly the weights of an uninterrupted one (same machine and thread
count). Training runs with ``torch.use_deterministic_algorithms(True)`` (restored afterwards); on CUDA
with ``warn_only=True``, because some backward kernels used by EDSR-PP (adaptive pooling, bilinear
upsampling) have no deterministic CUDA version, so exact resume is only promised on CPU.

:func:`cached_module` and :func:`fine_tune` keep finished modules under
``paths.cache_dir()/sr_modules/<fingerprint>/`` (``weights.pt``, ``config.json``, ``history.csv``,
``module.json``); the fingerprint hashes the configuration, the training data, the parent module (for
fine-tuning) and :data:`CODE_VERSION`.
"""
from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import inspect
import io
import json
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from tqdm import tqdm

from graspsr_lib import paths
from graspsr_lib.common import provenance
from graspsr_lib.common.atomic import atomic_write_text, replace_folder
from graspsr_lib.sr.networks import NETWORKS, build_network, count_parameters
from graspsr_lib.sr.patches import DEFAULT_PATCH, ImagePair, PatchSampler, pairs_fingerprint

CODE_VERSION = "graspsr.sr.training/1"
"""Part of every fingerprint: change it when a change of this module changes the trained weights."""

ITERATIONS_PER_EPOCH = 1000
"""Batches per "epoch" in the authors' code; the thesis's epoch counts are in these units."""

CHECKPOINT_FILE = "checkpoint.pt"
MODULE_FILE = "module.json"
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "weights.pt"
HISTORY_FILE = "history.csv"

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

    def __post_init__(self) -> None:
        if self.network not in NETWORKS:
            raise ValueError(f"network must be one of {sorted(NETWORKS)}, got {self.network!r}")
        if "scale" in self.network_kwargs:
            raise ValueError("network_kwargs must not hold 'scale': set TrainConfig.scale instead")
        for name in ("scale", "batch_size", "patch", "iterations", "checkpoint_every"):
            _check_positive_int(name, getattr(self, name))
        if self.threads is not None:
            _check_positive_int("threads", self.threads)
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

    def fingerprint(self, data_fingerprint: str, *, parent: str | None = None) -> str:
        """Hex sha256 of the canonical JSON of this config (less :data:`EXECUTION_FIELDS`), the data hash,
        the parent module's fingerprint (fine-tuning) and :data:`CODE_VERSION`."""
        if not isinstance(data_fingerprint, str) or not data_fingerprint:
            raise ValueError(f"data_fingerprint must be a non-empty string, got {data_fingerprint!r}")
        identity = {k: v for k, v in self.as_dict().items() if k not in EXECUTION_FIELDS}
        payload = {"config": identity, "data": data_fingerprint, "parent": parent, "code": CODE_VERSION}
        canonical = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


@dataclass
class TrainedModule:
    """A trained (or partly trained) module: the model in eval mode and how it was made.

    ``history``: L1 loss of each iteration done, in order. ``wall_time_s``: training time summed over
    resumed sessions. ``path``: its cache folder, when it was saved.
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

    @property
    def complete(self) -> bool:
        """Whether all ``config.iterations`` were run."""
        return self.iterations_done == self.config.iterations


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

    ``workdir`` holds ``checkpoint.pt``; a checkpoint of another fingerprint there is an error.
    ``data_fingerprint`` defaults to :func:`~graspsr_lib.sr.patches.pairs_fingerprint`. ``init``: a
    finished module whose weights start this run (fine-tuning; the optimizer starts fresh).
    ``stop_after``: stop once that many iterations are done (a checkpoint is written), returning an
    incomplete module. ``callback(iterations_done, loss)`` runs after each iteration (and its
    checkpoint); an exception from it interrupts the run. Returns the model in eval mode.
    """
    device = torch.device(device)
    sampler = PatchSampler(pairs, scale=config.scale, patch=config.patch, augment=config.augment, names=names)
    data_fp = data_fingerprint if data_fingerprint is not None else pairs_fingerprint(pairs)
    parent = init.fingerprint if init is not None else None
    fingerprint = config.fingerprint(data_fp, parent=parent)
    if stop_after is not None:
        _check_positive_int("stop_after", stop_after)
    end = config.iterations if stop_after is None else min(stop_after, config.iterations)
    checkpoint_path = Path(workdir) / CHECKPOINT_FILE
    with _training_environment(config, device):
        torch.manual_seed(config.seed)
        model = build_module_network(config).to(device)
        if init is not None:
            _check_init(init, config)
            model.load_state_dict(init.model.state_dict())
        optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, betas=config.betas, eps=config.eps)
        rng = np.random.default_rng(config.seed)
        history: list[float] = []
        wall_before = 0.0
        if checkpoint_path.is_file():
            state = _load_checkpoint(checkpoint_path, fingerprint, config)
            model.load_state_dict(state["model"])
            optimizer.load_state_dict(state["optimizer"])
            torch.set_rng_state(state["torch_rng"])
            rng.bit_generator.state = json.loads(state["numpy_rng"])
            history = state["history"].tolist()
            wall_before = float(state["wall_time_s"])
        start = len(history)
        session_start = time.perf_counter()

        def save() -> None:
            _atomic_torch_save(
                {
                    "fingerprint": fingerprint,
                    "code_version": CODE_VERSION,
                    "iteration": len(history),
                    "model": model.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "torch_rng": torch.get_rng_state(),
                    "numpy_rng": json.dumps(rng.bit_generator.state),
                    "history": torch.tensor(history, dtype=torch.float64),
                    "wall_time_s": wall_before + time.perf_counter() - session_start,
                },
                checkpoint_path,
            )

        model.train()
        bar = tqdm(
            total=config.iterations, initial=start, desc=f"{config.network} x{config.scale}", unit="it",
            mininterval=PROGRESS_MININTERVAL_S, disable=not progress,
        )
        try:
            for iteration in range(start, end):
                loss = _train_step(model, optimizer, sampler, rng, config, iteration, device)
                history.append(loss)
                done = iteration + 1
                if done % config.checkpoint_every == 0 or done == end:
                    save()
                bar.update()
                bar.set_postfix(loss=f"{loss:.4f}", refresh=False)
                if callback is not None:
                    callback(done, loss)
        finally:
            bar.close()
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
    ``<cache_root>/<fingerprint>/`` and an interrupted training resumes from ``<cache_root>/.<fingerprint>.work/``.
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
    """Write ``module`` to ``folder`` (replaced as a whole): weights, config, history and metadata."""
    folder = Path(folder)
    staged = folder.with_name(f".{folder.name}.staging")
    if staged.exists():
        shutil.rmtree(staged)
    staged.mkdir(parents=True)
    torch.save({k: v.detach().cpu() for k, v in module.model.state_dict().items()}, staged / WEIGHTS_FILE)
    (staged / CONFIG_FILE).write_text(json.dumps(module.config.as_dict(), indent=2, sort_keys=True) + "\n")
    (staged / HISTORY_FILE).write_text(_history_csv(module.history, module.config))
    metadata = {
        "fingerprint": module.fingerprint,
        "data_fingerprint": module.data_fingerprint,
        "parent_fingerprint": module.parent_fingerprint,
        "code_version": CODE_VERSION,
        "iterations_done": module.iterations_done,
        "wall_time_s": module.wall_time_s,
        "final_loss": module.history[-1] if module.history else None,
        "parameters": count_parameters(module.model),
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "git": provenance.git_state(),
        "packages": provenance.package_versions(("torch", "numpy")),
        "machine": provenance.machine(),
    }
    atomic_write_text(staged / MODULE_FILE, json.dumps(metadata, indent=2, sort_keys=True) + "\n")
    replace_folder(staged, folder)
    module.path = folder
    return folder


def load_module(path: Path, *, device: str | torch.device = "cpu") -> TrainedModule:
    """Load a module folder written by :func:`save_module`; the model is in eval mode on ``device``."""
    folder = Path(path)
    missing = [n for n in (MODULE_FILE, CONFIG_FILE, WEIGHTS_FILE, HISTORY_FILE) if not (folder / n).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder} is not a saved SR module: missing {missing}")
    metadata = json.loads((folder / MODULE_FILE).read_text())
    config = TrainConfig.from_dict(json.loads((folder / CONFIG_FILE).read_text()))
    model = build_module_network(config)
    try:
        model.load_state_dict(torch.load(folder / WEIGHTS_FILE, map_location="cpu", weights_only=True))
    except RuntimeError as error:
        raise ValueError(
            f"{folder / WEIGHTS_FILE} does not fit the network of {folder / CONFIG_FILE}: {error}"
        ) from None
    with open(folder / HISTORY_FILE, newline="") as handle:
        history = [float(row["loss"]) for row in csv.DictReader(handle)]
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
    )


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
    root = Path(cache_root) if cache_root is not None else paths.cache_dir() / "sr_modules"
    fingerprint = config.fingerprint(data_fingerprint, parent=parent.fingerprint if parent else None)
    folder = root / fingerprint
    if (folder / MODULE_FILE).is_file():
        return load_module(folder, device=device)
    workdir = root / f".{fingerprint}.work"
    trained = train_module(
        config,
        pairs() if callable(pairs) else pairs,
        workdir=workdir,
        progress=progress,
        data_fingerprint=data_fingerprint,
        init=parent,
        device=device,
    )
    save_module(trained, folder)
    shutil.rmtree(workdir, ignore_errors=True)
    return trained


def _train_step(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    sampler: PatchSampler,
    rng: np.random.Generator,
    config: TrainConfig,
    iteration: int,
    device: torch.device,
) -> float:
    """One Adam step on one sampled batch at the scheduled rate; returns the batch's L1 loss."""
    for group in optimizer.param_groups:
        group["lr"] = config.lr_at(iteration)
    lr_batch, target_batch = (t.to(device) for t in sampler.sample(config.batch_size, rng))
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
    return float(loss.item())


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
    state = torch.load(path, map_location="cpu", weights_only=True)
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


def _atomic_torch_save(obj: object, path: Path) -> None:
    """``torch.save`` to a temporary file beside ``path``, flushed to disk, then renamed over it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            torch.save(obj, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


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
