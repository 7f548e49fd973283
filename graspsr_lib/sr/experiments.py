"""Chapter III experiments as functions: what ``04_div2k_sr`` and ``05_ntire2018_tracks`` call.

* :class:`SRSettings`: every knob of a profile (network sizes, schedule, inference) and the
  :class:`~graspsr_lib.sr.training.TrainConfig` of each network built from it.
* :func:`load_sr_data`: DIV2K (train HR for training, validation HR for evaluation) when present under
  the data folder, else the embedded photographs split by :func:`~graspsr_lib.sr.embedded.embedded_split`;
  the two sides never share an image (:func:`check_disjoint`).
* Training: :func:`train_sr_models` (Table 3.1), :func:`train_denoisers` (Table 3.2), and
  :func:`graspsr_lib.sr.embsr.train_track` for tracks 2 and 3; everything through the module cache,
  so a notebook reuses what another trained with the same settings and data.
* Evaluation (:func:`evaluate`): outputs are 8-bit; PSNR/SSIM by a :class:`Protocol`, the DIV2K
  convention of the EDSR family (RGB, shave = scale + 6) or the benchmark convention (Y, shave = scale).
  Tracks 2 and 3 are scored after registering each output to HR by a translation (their inputs are
  not aligned with HR).
* Tables beside the thesis (:func:`table_3_1`, :func:`table_3_2`, :func:`ntire_table`), claim verdicts
  (:func:`ordering_verdict`) and the crop figures (:func:`comparison_figure`).
"""
from __future__ import annotations

import dataclasses
import inspect
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from graspsr_lib.report.compare import beside_thesis
from graspsr_lib.common.figures import new_figure
from graspsr_lib.report.thesis_numbers import thesis_table
from graspsr_lib.sr.datasets import benchmark_pairs, div2k_pairs, find_div2k_root, read_image
from graspsr_lib.common.cpu import default_precision
from graspsr_lib.sr.embedded import EMBEDDED_PHOTOS, embedded_names, embedded_split
from graspsr_lib.sr.embsr import (
    DEGRADED_SCALE,
    Chain,
    DegradedSet,
    bicubic_upscale,
    EMBSRConfig,
    ImageSet,
    crop_border,
    pyramid_pairs,
    real_track_inputs,
    recipe_fingerprint,
    register_track_inputs,
    registration_margin,
    run_chain,
    run_module,
    step_fingerprint,
    step_pairs,
    synthetic_track_inputs,
    train_denoiser,
    train_track1,
    x4_target,
)
from graspsr_lib.sr.figures import centre_crop_box
from graspsr_lib.sr.metrics import Channel, psnr, quantize_8bit, rgb_to_y, ssim
from graspsr_lib.sr.networks import NETWORKS, count_parameters
from graspsr_lib.sr.patches import ImagePair
from graspsr_lib.sr.protocol import Rounding, bicubic_baseline, bicubic_downscale, modcrop
from graspsr_lib.sr.registration import register
from graspsr_lib.common.cache import KEY_FILE
from graspsr_lib.sr.training import MODULE_FILE, MODULE_KIND, TrainConfig, TrainedModule, cached_module

SCALES: tuple[int, ...] = (2, 4, 8)
"""Scales of Table 3.1."""

DIV2K_SHAVE_EXTRA = 6
"""The EDSR family's DIV2K convention: shave = scale + 6 border pixels."""

DENOISER_SHAVE_PX = 6
"""Table 3.2 (x4 domain): border pixels left out after the registration margin is cropped."""

PUBLISHED_SET5_BICUBIC = {2: (33.66, 0.9299), 3: (30.39, 0.8682), 4: (28.42, 0.8104)}
"""Published Set5 bicubic PSNR (dB) and SSIM, Y channel, shave = scale (docs/protocols.md)."""

DENOISER_METHODS: dict[str, tuple[str, bool]] = {
    "DnCNN": ("dncnn", False),
    "DnResNet": ("dnresnet", False),
    "DnCNN (aligned)": ("dncnn", True),
    "DnResNet (aligned)": ("dnresnet", True),
}
"""Table 3.2 rows: method name (as the thesis) -> (network, trained on registered pairs)."""

DIV2K_LR_DEGRADATION: dict[int, str] = {2: "bicubic_x2", 4: "bicubic_x4", 8: "x8"}
"""DIV2K / NTIRE 2018 LR folders of the bicubic inputs at each scale (``x8``: NTIRE 2018 track 1)."""

DRY_RUN_TRAIN_CROP_PX = 128
"""Dry runs train on one centred crop of this side (its x8 input still holds a 16 px patch)."""

DRY_RUN_EVAL_CROP_PX = 112
"""Dry runs evaluate on one centred crop of this side (its registered x4 input still holds an SSIM window
after the 6 px shave of Table 3.2)."""

Budget = Literal["chain", "module"]

_COUNT_COLUMNS = ("networks", "parameters", "training_iterations", "batch_size", "patch_px")


PRECISIONS = ("auto", "fp32", "bf16")
"""Values of the notebooks' ``precision`` parameter."""


def training_bf16(precision: str) -> bool:
    """Whether training runs in bfloat16 autocast: ``"bf16"`` yes, ``"fp32"`` no, ``"auto"`` only on a CPU
    with native bf16 (:func:`graspsr_lib.common.cpu.default_precision`; emulated bf16 is several times
    slower than fp32)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {list(PRECISIONS)}, got {precision!r}")
    if precision == "auto":
        return default_precision() == "bf16"
    return precision == "bf16"


def resolve_device(name: str) -> str:
    """``"auto"``: ``"cuda"`` when available, else ``"cpu"``; ``"cpu"`` / ``"cuda"`` as given."""
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name not in ("cpu", "cuda") and not name.startswith("cuda:"):
        raise ValueError(f"device must be 'auto', 'cpu' or 'cuda[:N]', got {name!r}")
    return name


@dataclass(frozen=True)
class SRSettings:
    """Sizes, schedule and inference settings of one profile; defaults are the thesis's (paper profile).

    Networks: EDSR-PP / EDSR ``sr_blocks`` x ``sr_width`` (residual scaling ``sr_res_scale``, pyramid
    ``pyramid_variant``), DnResNet ``dn_blocks`` x ``dn_width``, DnCNN ``dncnn_depth`` x
    ``dncnn_width``, VDSR ``vdsr_depth`` x ``vdsr_width``, SRCNN ``srcnn_channels``.
    ``bicubic_residual``: EDSR and EDSR-PP predict a residual over bicubic (CPU profiles); SRCNN and
    VDSR get it too when their builders accept a ``bicubic_residual`` argument.
    Training: ``iterations`` per long training with rate ``lr``, multiplied by ``lr_decay`` after
    the fraction ``lr_step_fraction`` of it (thesis: 300 epochs, 1e-4, x0.1 after 100 epochs);
    ``fine_tune_iterations`` at ``fine_tune_lr`` for recycled and re-trained modules. SRCNN and VDSR
    work at HR resolution on ``2 * patch`` pixel patches. ``edsr_budget``: the EDSR baseline at scale s
    is trained for the iterations of the EMBSR chain at s (``"chain"``: x2 one, x4 two, x8 three
    long trainings plus the re-trainings) or of one module (``"module"``). ``single_networks_at_x8``:
    also train SRCNN and VDSR at x8 (the thesis has none).
    """

    sr_blocks: int = 32
    sr_width: int = 256
    sr_res_scale: float = 0.1
    pyramid_variant: str = "thesis"
    bicubic_residual: bool = False
    dn_blocks: int = 16
    dn_width: int = 128
    dncnn_depth: int = 17
    dncnn_width: int = 64
    vdsr_depth: int = 20
    vdsr_width: int = 64
    srcnn_channels: tuple[int, int] = (64, 32)
    batch_size: int = 16
    patch: int = 48
    iterations: int = 300_000
    lr: float = 1e-4
    lr_step_fraction: float = 1 / 3
    lr_decay: float = 0.1
    fine_tune_iterations: int = 100_000
    fine_tune_lr: float = 1e-5
    bf16: bool = False
    seed: int = 0
    sequential_retraining: bool = True
    self_ensemble: bool = True
    edsr_budget: Budget = "chain"
    single_networks_at_x8: bool = False
    tile: int = 256
    overlap: int = 16
    rounding: Rounding = "per_pass"
    channels_last: bool = True
    validation_images: int = 2
    validate_every: int = 1000
    srcnn_lr: float = 1e-4
    x8_patch: int = 48
    threads: int | None = None

    def __post_init__(self) -> None:
        if self.edsr_budget not in ("chain", "module"):
            raise ValueError(f"edsr_budget must be 'chain' or 'module', got {self.edsr_budget!r}")
        if not 0 < self.lr_step_fraction <= 1:
            raise ValueError(f"lr_step_fraction must be in (0, 1], got {self.lr_step_fraction!r}")
        object.__setattr__(self, "srcnn_channels", tuple(int(c) for c in self.srcnn_channels))

    def for_dry_run(self) -> SRSettings:
        """One iteration of every training at these model sizes, on batches of 2 patches of 16 px, no ensemble."""
        return dataclasses.replace(self, iterations=1, fine_tune_iterations=1, batch_size=2, patch=16,
                                   self_ensemble=False, validation_images=0, x8_patch=16)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def schedule(self, iterations: int) -> tuple[tuple[int, float], ...]:
        """``lr_milestones`` of a training of ``iterations``: the decay after ``lr_step_fraction`` of it."""
        step = round(iterations * self.lr_step_fraction)
        return ((step, self.lr * self.lr_decay),) if 1 <= step < iterations else ()

    def train_config(self, network: str, *, scale: int = 1, iterations: int | None = None) -> TrainConfig:
        """The :class:`TrainConfig` of ``network`` (``edsr_pp``, ``edsr``, ``srcnn``, ``vdsr``, ``dncnn``,
        ``dnresnet``) at ``scale`` for ``iterations`` (default ``self.iterations``)."""
        kwargs: dict[str, Any]
        patch = self.patch
        if network in ("edsr_pp", "edsr"):
            kwargs = {"n_resblocks": self.sr_blocks, "n_feats": self.sr_width, "res_scale": self.sr_res_scale,
                      "bicubic_residual": self.bicubic_residual}
            if network == "edsr_pp":
                kwargs["variant"] = self.pyramid_variant
        elif network == "srcnn":
            kwargs, patch = {"channels": list(self.srcnn_channels)}, 2 * self.patch
            kwargs.update(_residual_option("srcnn", self.bicubic_residual))
        elif network == "vdsr":
            kwargs, patch = {"depth": self.vdsr_depth, "width": self.vdsr_width}, 2 * self.patch
            kwargs.update(_residual_option("vdsr", self.bicubic_residual))
        elif network == "dncnn":
            kwargs = {"depth": self.dncnn_depth, "width": self.dncnn_width}
        elif network == "dnresnet":
            kwargs = {"n_resblocks": self.dn_blocks, "n_feats": self.dn_width}
        else:
            raise ValueError(f"no training settings for network {network!r}")
        n = self.iterations if iterations is None else iterations
        lr = self.srcnn_lr if network == "srcnn" else self.lr
        milestones = tuple((i, r * lr / self.lr) for i, r in self.schedule(n))
        return TrainConfig(network=network, network_kwargs=kwargs, scale=scale, batch_size=self.batch_size,
                           patch=patch, iterations=n, lr=lr, lr_milestones=milestones, seed=self.seed,
                           bf16=self.bf16, checkpoint_every=max(1, min(1000, n)), threads=self.threads,
                           channels_last=self.channels_last, validation_images=self.validation_images,
                           validate_every=min(self.validate_every, n) if self.validation_images else 0)

    def embsr_config(self) -> EMBSRConfig:
        return EMBSRConfig(
            sr_module=self.train_config("edsr_pp", scale=2), denoiser=self.train_config("dnresnet"),
            fine_tune_iterations=self.fine_tune_iterations, fine_tune_lr=self.fine_tune_lr,
            sequential_retraining=self.sequential_retraining, self_ensemble=self.self_ensemble,
            rounding=self.rounding, tile=self.tile, overlap=self.overlap)

    def edsr_iterations(self, scale: int) -> int:
        """Training iterations of the EDSR baseline at ``scale`` under ``edsr_budget``."""
        if self.edsr_budget == "module":
            return self.iterations
        long_trainings = {2: 1, 4: 2, 8: 3}[scale]
        retrainings = 2 if scale == 8 and self.sequential_retraining else 0
        return long_trainings * self.iterations + retrainings * self.fine_tune_iterations


@dataclass(frozen=True)
class SRData:
    """Training and evaluation HR images of a run and where they come from."""

    kind: Literal["real", "embedded"]
    description: str
    root: Path | None
    train: ImageSet
    evaluation: ImageSet
    train_files: Mapping[str, Path]
    eval_files: Mapping[str, Path]
    div2k_root: Path | None = None
    cropped: bool = False


def load_sr_data(
    data_dir: Path | None, *, n_train: int, n_eval: int, seed: int, train_crop_px: int = 0, eval_crop_px: int = 0,
    n_validation: int = 0, grey_training: bool = True,
) -> SRData:
    """DIV2K when ``data_dir`` holds ``DIV2K_train_HR`` and ``DIV2K_valid_HR``, else the embedded photographs.

    DIV2K: the first ``n_train`` training images (0001, ...) and the first ``n_eval`` validation images
    (0801, ..., the thesis's 0801-0810 for 10). Embedded: the colour photographs split by scene group
    (``embedded_split(n_eval, seed=seed)``), the first ``n_train`` of the training side. ``n_train = 0``
    takes all. ``train_crop_px`` / ``eval_crop_px > 0`` keep only a centred square of that side (a
    multiple of 8) of every training / evaluation image (dry runs).

    Embedded photographs: evaluation images are colour (RGB PSNR); with ``grey_training`` the grey
    photographs (replicated to 3 channels) join the training side. ``n_validation``: that many colour
    training-side images are put **last** in the training set, where
    :attr:`graspsr_lib.sr.training.TrainConfig.validation_images` holds them apart from training to
    measure convergence (never evaluation images, never Set5). DIV2K keeps its file order (the last
    training images are the held-apart ones).
    """
    root = find_div2k_root(data_dir) if data_dir is not None and Path(data_dir).is_dir() else None
    if root is not None and all(any((root / f"DIV2K_{s}_HR").glob("*.png")) for s in ("train", "valid")):
        train_files = _first(sorted((root / "DIV2K_train_HR").glob("[0-9][0-9][0-9][0-9].png")), n_train)
        eval_files = _first(sorted((root / "DIV2K_valid_HR").glob("[0-9][0-9][0-9][0-9].png")), n_eval)
        kind: Literal["real", "embedded"] = "real"
        description = (f"DIV2K: {len(train_files)} training HR images ({train_files[0].stem}-"
                       f"{train_files[-1].stem}), {len(eval_files)} validation HR images "
                       f"({eval_files[0].stem}-{eval_files[-1].stem})")
        train = {p.stem: p for p in train_files}
        evaluation = {p.stem: p for p in eval_files}
    else:
        train_names, eval_names = embedded_split(n_eval, seed=seed, names=embedded_names(colour_only=True))
        if n_validation >= len(train_names):
            raise ValueError(f"load_sr_data: n_validation={n_validation} leaves no colour training image "
                             f"(the colour training side is {train_names})")
        held = train_names[len(train_names) - n_validation:] if n_validation else []
        grey = [n for n in embedded_names() if EMBEDDED_PHOTOS[n].grey] if grey_training else []
        train_names = [n for n in train_names if n not in held] + grey
        train_names = (train_names[:n_train] if n_train else train_names) + held
        train = {n: EMBEDDED_PHOTOS[n].path() for n in train_names}
        evaluation = {n: EMBEDDED_PHOTOS[n].path() for n in eval_names}
        kind, root = "embedded", None
        description = (f"embedded photographs split by scene group (seed {seed}): train {train_names}"
                       f"{f' (the last {len(held)} held apart for validation: {held})' if held else ''}, "
                       f"evaluation {eval_names}")
    check_disjoint(train, evaluation)
    if train_crop_px or eval_crop_px:
        description += f"; centred crops of {train_crop_px or 'full'} (train) and {eval_crop_px or 'full'} px (eval)"
    return SRData(kind, description, root, _image_set(train, train_crop_px),
                  _image_set(evaluation, eval_crop_px, MIN_EVAL_SIDE_PX, "evaluation"),
                  train, evaluation, root, bool(train_crop_px or eval_crop_px))


def check_disjoint(train: Mapping[str, Path], evaluation: Mapping[str, Path]) -> None:
    """Raise ``ValueError`` if a name or a file (resolved path or identical bytes) is on both sides."""
    shared = sorted(set(train) & set(evaluation))
    paths = {Path(p).resolve() for p in train.values()} & {Path(p).resolve() for p in evaluation.values()}
    sizes = {Path(p).stat().st_size: p for p in train.values()}
    same_bytes = [(sizes[Path(q).stat().st_size], q) for q in evaluation.values()
                  if Path(q).stat().st_size in sizes
                  and Path(sizes[Path(q).stat().st_size]).read_bytes() == Path(q).read_bytes()]
    if shared or paths or same_bytes:
        raise ValueError(f"training and evaluation images overlap: names {shared}, files {sorted(map(str, paths))}, "
                         f"identical files {[(str(a), str(b)) for a, b in same_bytes]}")


@dataclass(frozen=True)
class Protocol:
    """How an SR output is scored: ``channel`` (``rgb`` or ``y``), shave ``scale + shave_extra``.

    With ``channel="y"`` the Y of each 8-bit RGB image is rounded to 8 bit first when ``round_y``
    (MATLAB's ``rgb2ycbcr`` on uint8 images, as the benchmark numbers were made).
    """

    name: str
    channel: Channel
    shave_extra: int
    round_y: bool = True

    def shave(self, scale: int) -> int:
        return scale + self.shave_extra

    def as_dict(self) -> dict[str, Any]:
        return {"convention": self.name, "channel": self.channel, "shave": f"scale + {self.shave_extra}",
                "y_rounded_to_8bit": self.round_y if self.channel == "y" else None,
                "outputs": "clipped and rounded to 8 bit before the metric"}


DIV2K_CONVENTION = Protocol("DIV2K (EDSR family): RGB, shave = scale + 6", "rgb", DIV2K_SHAVE_EXTRA)
BENCHMARK_CONVENTION = Protocol("benchmark: Y (BT.601), shave = scale", "y", 0)


def score(sr: np.ndarray, hr: np.ndarray, *, scale: int, protocol: Protocol) -> tuple[float, float]:
    """``(psnr_db, ssim)`` of uint8 ``sr`` against uint8 ``hr`` (same ``(H, W, 3)``) by ``protocol``."""
    if sr.shape != hr.shape:
        raise ValueError(f"score: SR output {sr.shape} and HR {hr.shape} differ in shape")
    a, b = sr, hr
    if protocol.channel == "y":
        a, b = rgb_to_y(sr), rgb_to_y(hr)
        if protocol.round_y:
            a, b = quantize_8bit(a), quantize_8bit(b)
    shave = protocol.shave(scale)
    return (psnr(a, b, channel=protocol.channel, shave=shave), ssim(a, b, channel=protocol.channel, shave=shave))


@dataclass(frozen=True)
class EvalPair:
    """One evaluation image: HR (cropped to a multiple of the scale) and its LR input, with their origins."""

    name: str
    hr: np.ndarray
    lr: np.ndarray
    scale: int
    hr_source: str
    lr_source: str


def check_pair(hr: np.ndarray, lr: np.ndarray, scale: int, *, hr_name: str, lr_name: str) -> np.ndarray:
    """``modcrop(hr, scale)`` after checking that ``lr`` is exactly ``1 / scale`` of it.

    The stated rule for sizes not divisible by the scale: HR is cropped to the largest multiple of
    ``scale``, keeping the top-left corner (as the benchmarks do). A mismatch names both files.
    """
    cropped = modcrop(hr, scale)
    expected = (cropped.shape[0] // scale, cropped.shape[1] // scale)
    if lr.shape[:2] != expected:
        raise ValueError(
            f"HR image {hr_name} ({hr.shape[1]}x{hr.shape[0]} px, cropped to {cropped.shape[1]}x{cropped.shape[0]}) "
            f"and LR image {lr_name} ({lr.shape[1]}x{lr.shape[0]} px) do not match at x{scale}: expected an LR "
            f"image of {expected[1]}x{expected[0]} px"
        )
    return cropped


def bicubic_eval_pairs(
    data: SRData, scale: int, *, rounding: Rounding = "per_pass", degradation: str | None = None
) -> list[EvalPair]:
    """Evaluation pairs at ``scale``: the DIV2K LR files of ``degradation`` (e.g. ``"bicubic_x4"``,
    ``"x8"``) when present, else MATLAB-bicubic downscales of the HR images."""
    files = _div2k_lr_files(data, degradation) if degradation else None
    pairs = []
    for name, hr in data.evaluation.images.items():
        hr_name = str(data.eval_files[name])
        if files is not None:
            lr = read_image(files[name])
            cropped = check_pair(hr, lr, scale, hr_name=hr_name, lr_name=str(files[name]))
            pairs.append(EvalPair(name, cropped, lr, scale, hr_name, str(files[name])))
        else:
            lr = bicubic_downscale(hr, scale, rounding=rounding)
            pairs.append(EvalPair(name, modcrop(hr, scale), lr, scale, hr_name,
                                  f"MATLAB bicubic x1/{scale} ({rounding} rounding)"))
    return pairs


def benchmark_eval_pairs(set_root: Path, scale: int, *, limit: int = 0, crop_px: int = 0) -> list[EvalPair]:
    """The provided HR/LR pairs of a benchmark set (``Set5/HR``, ``Set5/LR_bicubic/X<s>``), sizes checked.

    ``limit > 0`` keeps the first ``limit`` images; ``crop_px > 0`` keeps a centred crop (dry runs).
    """
    pairs = []
    for pair in benchmark_pairs(set_root, scale)[: limit or None]:
        hr, lr = read_image(pair.hr_path), read_image(pair.lr_paths[0])
        hr = check_pair(hr, lr, scale, hr_name=str(pair.hr_path), lr_name=str(pair.lr_paths[0]))
        if crop_px:
            top, left, side = centre_crop_box(hr.shape, crop_px, scale)
            hr, lr = hr[top:top + side, left:left + side], lr[top // scale:(top + side) // scale,
                                                             left // scale:(left + side) // scale]
        pairs.append(EvalPair(pair.name, hr, lr, scale, str(pair.hr_path), str(pair.lr_paths[0])))
    return pairs


@dataclass(frozen=True)
class SRMethod:
    """A way from an 8-bit LR image to an 8-bit SR image, with the modules it runs."""

    name: str
    scale: int
    upscale: Callable[[np.ndarray], np.ndarray]
    modules: tuple[TrainedModule, ...] = ()
    self_ensemble: bool = False

    @property
    def parameters(self) -> int:
        return sum(count_parameters(m.model) for m in self.modules)


def bicubic_method(scale: int) -> SRMethod:
    return SRMethod("Bicubic", scale, lambda lr: bicubic_upscale(lr, scale))


def module_method(name: str, module: TrainedModule, settings: SRSettings, *, self_ensemble: bool = False,
                  pre_upsample: int = 0, device: str = "cpu") -> SRMethod:
    """One trained network; ``pre_upsample = s`` first upscales by MATLAB bicubic (SRCNN, VDSR)."""
    scale = pre_upsample or module.config.scale

    def upscale(lr: np.ndarray) -> np.ndarray:
        image = bicubic_upscale(lr, pre_upsample) if pre_upsample else lr
        return run_module(module, image, self_ensemble=self_ensemble, tile=settings.tile,
                          overlap=settings.overlap, device=device)

    return SRMethod(name, scale, upscale, (module,), self_ensemble)


def chain_method(name: str, chain: Chain, settings: SRSettings, *, device: str = "cpu") -> SRMethod:
    def upscale(lr: np.ndarray) -> np.ndarray:
        return run_chain(chain, lr, tile=settings.tile, overlap=settings.overlap, device=device)

    return SRMethod(name, chain.scale, upscale, tuple(m for _, m in chain.modules), chain.self_ensemble)


def evaluate(
    methods: Sequence[SRMethod],
    pairs: Sequence[EvalPair],
    protocol: Protocol,
    *,
    register_to_hr: bool = False,
    max_shift_px: float = 32.0,
    outputs: dict[tuple[str, str], np.ndarray] | None = None,
    keep: Sequence[str] = (),
) -> pd.DataFrame:
    """One row per (method, image): ``psnr_db``, ``ssim``, ``runtime_s`` and the protocol.

    ``register_to_hr``: the output is first aligned to HR by a sub-pixel translation
    (:func:`graspsr_lib.sr.registration.register`, at most ``max_shift_px`` HR px); ``psnr_db`` and
    ``ssim`` are then those of the aligned output and ``psnr_unregistered_db`` that of the raw one.
    ``outputs``: filled with the (raw) output of every method on the images named in ``keep``,
    keyed ``(method, image)`` (for figures).
    """
    rows = []
    for method in methods:
        for pair in pairs:
            if pair.scale != method.scale:
                raise ValueError(f"{method.name} is x{method.scale} but pair {pair.name} is x{pair.scale}")
            start = time.perf_counter()
            sr = method.upscale(pair.lr)
            runtime = time.perf_counter() - start
            if sr.shape != pair.hr.shape:
                raise ValueError(f"{method.name} made {sr.shape} from {pair.lr_source}, expected {pair.hr.shape}")
            if outputs is not None and pair.name in keep:
                outputs[(method.name, pair.name)] = sr
            row: dict[str, Any] = {"method": method.name, "scale": method.scale, "image": pair.name}
            if register_to_hr:
                aligned, (dy, dx) = register(sr, pair.hr, max_shift_px=max_shift_px)
                row["psnr_unregistered_db"] = score(sr, pair.hr, scale=pair.scale, protocol=protocol)[0]
                row["shift_y_px"], row["shift_x_px"] = dy, dx
                sr = aligned
            row["psnr_db"], row["ssim"] = score(sr, pair.hr, scale=pair.scale, protocol=protocol)
            row.update(runtime_s=runtime, output_mpx=sr.shape[0] * sr.shape[1] / 1e6,
                       self_ensemble=method.self_ensemble, channel=protocol.channel,
                       shave=protocol.shave(pair.scale))
            rows.append(row)
    return pd.DataFrame(rows)


def summarise(per_image: pd.DataFrame, keys: Sequence[str] = ("scale", "method")) -> pd.DataFrame:
    """Mean PSNR, SSIM and runtime per ``keys`` (in first-appearance order) with the image count."""
    values = [c for c in ("psnr_db", "ssim", "psnr_unregistered_db", "runtime_s") if c in per_image.columns]
    grouped = per_image.groupby(list(keys), sort=False)
    table = grouped[values].mean().reset_index()
    table["images"] = pd.array(grouped.size().to_numpy(), dtype="Int64")
    table["ms_per_output_mpx"] = (grouped["runtime_s"].sum() / grouped["output_mpx"].sum() * 1000).to_numpy()
    return table


def not_run_rows(methods: Sequence[str], scales: Sequence[int], reason: str) -> pd.DataFrame:
    """Rows of a table that could not be computed: NaN values and ``note = "not run: <reason>"``."""
    return pd.DataFrame([{"scale": s, "method": m, "psnr_db": math.nan, "ssim": math.nan, "note": f"not run: {reason}"}
                         for s in scales for m in methods])


def train_single_network(network: str, scale: int, data: SRData, settings: SRSettings, *,
                         cache_root: Path | None = None, progress: bool = True, device: str = "cpu"
                         ) -> TrainedModule:
    """EDSR (on LR input) or SRCNN / VDSR (on the bicubic-upscaled input) at ``scale``, cached."""
    pre = network in ("srcnn", "vdsr")
    if pre:
        config = settings.train_config(network, scale=1)
        data_fp = recipe_fingerprint(recipe="pre_upsampled", step=step_fingerprint(
            data.train, (scale, 1), multiple=scale, rounding=settings.rounding), scale=scale)
    else:
        config = settings.train_config(network, scale=scale, iterations=settings.edsr_iterations(scale))
        if scale == 8:
            config = dataclasses.replace(config, patch=settings.x8_patch)
        data_fp = step_fingerprint(data.train, (scale, 1), multiple=scale, rounding=settings.rounding)

    def build() -> list[ImagePair]:
        return pyramid_pairs(data.train, scale, patch=config.patch, rounding=settings.rounding, pre_upsample=pre)

    return cached_module(config, build, data_fp, cache_root=cache_root, progress=progress, device=device)


@dataclass
class SRModels:
    """The trained networks of Table 3.1: EMBSR's track-1 modules and the single networks per scale."""

    track1: dict[str, TrainedModule]
    edsr: dict[int, TrainedModule]
    srcnn: dict[int, TrainedModule] = field(default_factory=dict)
    vdsr: dict[int, TrainedModule] = field(default_factory=dict)


def train_sr_models(data: SRData, settings: SRSettings, *, cache_root: Path | None = None, progress: bool = True,
                    device: str = "cpu", single_networks: bool = True) -> SRModels:
    """EMBSR track 1 (:func:`graspsr_lib.sr.embsr.train_track1`), EDSR at x2/x4/x8, and (when
    ``single_networks``) SRCNN and VDSR at x2/x4 (and x8 with ``settings.single_networks_at_x8``)."""
    common = {"cache_root": cache_root, "progress": progress, "device": device}
    track1 = train_track1(data.train, settings.embsr_config(), **common)
    edsr = {s: train_single_network("edsr", s, data, settings, **common) for s in SCALES}
    models = SRModels(track1, edsr)
    if single_networks:
        scales = SCALES if settings.single_networks_at_x8 else (2, 4)
        models.srcnn = {s: train_single_network("srcnn", s, data, settings, **common) for s in scales}
        models.vdsr = {s: train_single_network("vdsr", s, data, settings, **common) for s in scales}
    return models


def table_3_1_methods(models: SRModels, chains: Mapping[int, Chain], settings: SRSettings, scale: int, *,
                      device: str = "cpu") -> list[SRMethod]:
    """Bicubic, SRCNN, VDSR, EDSR, EDSR+ (self-ensemble, when ``settings.self_ensemble``), EDSR-PP (the
    x2 module, single pass) and EMBSR."""
    methods = [bicubic_method(scale)]
    for name, trained in (("SRCNN", models.srcnn), ("VDSR", models.vdsr)):
        if scale in trained:
            methods.append(module_method(name, trained[scale], settings, pre_upsample=scale, device=device))
    methods.append(module_method("EDSR", models.edsr[scale], settings, device=device))
    if settings.self_ensemble:
        methods.append(module_method("EDSR+", models.edsr[scale], settings, self_ensemble=True, device=device))
    if scale == 2:
        methods.append(module_method("EDSR-PP", models.track1["sr2to1"], settings, device=device))
    methods.append(chain_method("EMBSR", chains[scale], settings, device=device))
    return methods


def table_3_1(ours: pd.DataFrame) -> pd.DataFrame:
    """Our mean PSNR per (scale, method) beside the thesis's Table 3.1.

    The thesis's "EDSR" column is put beside our EDSR+ (self-ensembled EDSR): it is likely EDSR+
    (``docs/protocols.md``); our single-pass EDSR and EDSR-PP rows have no thesis value.
    """
    thesis = thesis_table("table_3_1")
    thesis["method"] = thesis["method"].replace({"EDSR": "EDSR+"})
    thesis["scale"] = thesis["scale"].astype("int64")
    table = beside_thesis(ours.astype({"scale": "int64"}), thesis, keys=["scale", "method"],
                          value_columns=["psnr_db"])
    extra = ours.set_index(["scale", "method"])[[c for c in ("ssim", "images") if c in ours.columns]]
    return table.join(extra, on=["scale", "method"]).sort_values("scale", kind="stable").reset_index(drop=True)


def denoiser_eval_pairs(degraded: DegradedSet, data: SRData, *, rounding: Rounding = "per_pass",
                        max_shift_px: float = 8.0) -> list[EvalPair]:
    """Table 3.2's evaluation pairs (x4 domain): each registered degraded input and its x4 bicubic target,
    both cropped by the registration margin."""
    pairs = []
    for name, (aligned, shift) in register_track_inputs(degraded, data.evaluation, rounding=rounding,
                                                        max_shift_px=max_shift_px).items():
        margin = registration_margin(shift)
        target = x4_target(degraded, data.evaluation, name, rounding)
        source = str(degraded.files.get(name, f"synthetic {degraded.track} input of {name}"))
        pairs.append(EvalPair(name, crop_border(target, margin), crop_border(aligned, margin), 1,
                              f"x4 bicubic of {data.eval_files[name]}", f"{source}, registered"))
    return pairs


def train_denoisers(degraded: DegradedSet, data: SRData, settings: SRSettings, *, cache_root: Path | None = None,
                    progress: bool = True, device: str = "cpu") -> dict[str, TrainedModule]:
    """The four networks of Table 3.2, keyed by the thesis's method names (:data:`DENOISER_METHODS`)."""
    return {name: train_denoiser(settings.train_config(network), degraded, data.train, registered=registered,
                                 rounding=settings.rounding, cache_root=cache_root, progress=progress,
                                 device=device)
            for name, (network, registered) in DENOISER_METHODS.items()}


def denoiser_methods(denoisers: Mapping[str, TrainedModule], settings: SRSettings, *, device: str = "cpu"
                     ) -> list[SRMethod]:
    """Table 3.2's methods (single pass) and the unrestored registered input as a reference row."""
    identity = SRMethod("Registered input (no restoration)", 1, lambda lr: lr)
    return [identity] + [module_method(n, m, settings, device=device) for n, m in denoisers.items()]


DENOISER_PROTOCOL = Protocol("x4 domain: RGB, shave 6 after the registration margin", "rgb", DENOISER_SHAVE_PX - 1)
"""Table 3.2: RGB PSNR against the x4 bicubic downscale of HR; shave = 1 + 5 = 6 LR pixels (scale 1)."""


def table_3_2(ours: pd.DataFrame) -> pd.DataFrame:
    """Our mean PSNR per method beside the thesis's Table 3.2."""
    thesis = thesis_table("table_3_2")[["method", "psnr_db"]]
    table = beside_thesis(ours, thesis, keys=["method"], value_columns=["psnr_db"])
    return table.join(ours.set_index("method")[["ssim", "images"]], on="method")


def track_inputs(data: SRData, track: str, *, side: Literal["train", "evaluation"], seed: int) -> DegradedSet:
    """Degraded x4 inputs of ``track`` for one side of ``data``: the real NTIRE 2018 files when DIV2K has
    them (``DIV2K_{train,valid}_LR_<track>``), else the synthetic track of
    :mod:`graspsr_lib.sr.degradations` with per-image seeds from ``seed``."""
    images = data.train if side == "train" else data.evaluation
    if data.div2k_root is not None and not data.cropped:
        split = "train" if side == "train" else "valid"
        if (data.div2k_root / f"DIV2K_{split}_LR_{track}").is_dir():
            return real_track_inputs(data.div2k_root, split, track, images.names)  # type: ignore[arg-type]
    return synthetic_track_inputs(images, track, seed=seed)


def track_eval_pairs(degraded: DegradedSet, data: SRData) -> list[EvalPair]:
    """Tracks 2/3 evaluation: the raw (unregistered) degraded input and the HR image cropped to a multiple of 4."""
    pairs = []
    for name, lr in degraded.inputs.items():
        hr_name = str(data.eval_files[name])
        lr_name = str(degraded.files.get(name, f"synthetic {degraded.track} input of {name}"))
        hr = check_pair(data.evaluation.images[name], lr, DEGRADED_SCALE, hr_name=hr_name, lr_name=lr_name)
        pairs.append(EvalPair(name, hr, lr, DEGRADED_SCALE, hr_name, lr_name))
    return pairs


def ntire_table(thesis_name: str, ours: pd.DataFrame, *, evaluated_on: str) -> pd.DataFrame:
    """The thesis's rows of Table 3.3, 3.4 or 3.5 as reported, then ours, with where each was measured.

    ``runtime_s``: the thesis's is the challenge's (Table 3.3 only), ours seconds per image here.
    """
    thesis = thesis_table(thesis_name)
    thesis.insert(0, "source", "thesis (NTIRE 2018, DIV2K test set)")
    thesis["evaluated_on"] = "DIV2K test set (100 images, ground truth not public)"
    mine = ours.copy()
    mine.insert(0, "source", "ours")
    mine["evaluated_on"] = evaluated_on
    columns = ["source", "method", "rank", "psnr_db", "ssim", "runtime_s"]
    columns += [c for c in ("psnr_unregistered_db", "images") if c in mine.columns] + ["evaluated_on"]
    table = pd.concat([thesis, mine], ignore_index=True).reindex(columns=columns)
    return table.astype({c: "Int64" for c in ("rank", "images") if c in table.columns})


def ordering_verdict(better: str, worse: str, table: pd.DataFrame, *, value: str = "psnr_db",
                     key: str = "method") -> str:
    """``"holds: A x > B y (+d)"`` or ``"does not hold: ..."`` for the claim "A beats B" in ``table``."""
    rows = table.set_index(key)[value]
    if better not in rows or worse not in rows or pd.isna(rows[better]) or pd.isna(rows[worse]):
        return f"not run: {better} or {worse} missing"
    a, b = float(rows[better]), float(rows[worse])
    relation = ">" if a > b else "<="
    word = "holds" if a > b else "does not hold"
    return f"{word}: {better} {a:.3f} {relation} {worse} {b:.3f} ({a - b:+.3f})"


def beats_bicubic_verdict(table: pd.DataFrame, *, value: str = "psnr_db") -> str:
    """Whether every non-bicubic method of ``table`` (scale, method, value) beats bicubic at its scale."""
    failures, checked = [], 0
    for scale, group in table.groupby("scale"):
        rows = group.set_index("method")[value].dropna()
        if "Bicubic" not in rows:
            continue
        for method, psnr_db in rows.items():
            if method == "Bicubic":
                continue
            checked += 1
            if not psnr_db > rows["Bicubic"]:
                failures.append(f"{method} x{scale} ({psnr_db - rows['Bicubic']:+.3f} dB)")
    if checked == 0:
        return "not run"
    return f"holds for all {checked} (method, scale) cells" if not failures else \
        f"does not hold for {', '.join(failures)} of {checked}"


def training_cost(modules: Sequence[TrainedModule], known: Mapping[str, TrainedModule]) -> tuple[int, float]:
    """``(iterations, seconds)`` of training ``modules`` and their ancestors in ``known`` (by fingerprint),
    each counted once: a recycled module's cost includes its parent's."""
    seen: dict[str, TrainedModule] = {}
    stack = list(modules)
    while stack:
        module = stack.pop()
        if module.fingerprint in seen:
            continue
        seen[module.fingerprint] = module
        if module.parent_fingerprint and module.parent_fingerprint in known:
            stack.append(known[module.parent_fingerprint])
    return sum(m.iterations_done for m in seen.values()), sum(m.wall_time_s for m in seen.values())


def budget_table(methods: Sequence[SRMethod], known: Mapping[str, TrainedModule]) -> pd.DataFrame:
    """Parameters, training iterations and seconds of each learned method (ancestors included)."""
    rows = []
    for method in methods:
        if not method.modules:
            continue
        iterations, seconds = training_cost(method.modules, known)
        config = method.modules[0].config
        rows.append({"scale": method.scale, "method": method.name, "networks": len(method.modules),
                     "parameters": method.parameters, "training_iterations": iterations,
                     "training_s": seconds, "batch_size": config.batch_size, "patch_px": config.patch,
                     "self_ensemble": method.self_ensemble})
    return pd.DataFrame(rows).astype({c: "Int64" for c in _COUNT_COLUMNS if rows})


def module_table(modules: Mapping[str, TrainedModule], cached_before: set[str], roles: Mapping[str, str]
                 ) -> pd.DataFrame:
    """One row per named module: network, size, training, fingerprint and whether this run trained it."""
    rows = []
    for name, module in modules.items():
        config = module.config
        rows.append({"module": name, "role": roles.get(name, ""), "network": config.network,
                     "network_kwargs": json.dumps(dict(config.network_kwargs), sort_keys=True), "scale": config.scale,
                     "parameters": count_parameters(module.model), "iterations": module.iterations_done,
                     "final_loss": module.history[-1] if module.history else math.nan,
                     "training_s": module.wall_time_s, "fingerprint": module.fingerprint[:12],
                     "parent": (module.parent_fingerprint or "")[:12],
                     "origin": "cache" if module.fingerprint in cached_before else "trained in this run"})
    return pd.DataFrame(rows)


def cached_fingerprints(cache_root: Path) -> set[str]:
    """Fingerprints (full key digests) of the finished modules in the module cache at ``cache_root``
    (the ``cache_root`` of :func:`graspsr_lib.sr.training.cached_module`): the digests recorded in the
    ``key.json`` of every complete entry ``<cache_root>/sr_module/<digest[:16]>/``."""
    folder = Path(cache_root) / MODULE_KIND
    if not folder.is_dir():
        return set()
    found = set()
    for key_file in folder.glob(f"[!.]*/{KEY_FILE}"):
        try:
            digest = json.loads(key_file.read_text()).get("digest")
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(digest, str) and (key_file.parent / MODULE_FILE).is_file():
            found.add(digest)
    return found


def comparison_figure(rows: Sequence[tuple[str, Sequence[tuple[str, np.ndarray, float | None]]]], *,
                      crop_px: int = 128, multiple: int = 8, panel_in: float = 1.7) -> Figure:
    """One row per image: the same centred HR crop of each ``(label, uint8 image, psnr or None)``.

    Every image of a row has the HR size; the PSNR (if given) is printed under its label.
    """
    if not rows:
        raise ValueError("comparison_figure needs at least one row")
    ncols = max(len(panels) for _, panels in rows)
    fig, axes = new_figure(ncols * panel_in, len(rows) * (panel_in + 0.25), nrows=len(rows), ncols=ncols,
                           squeeze=False)
    for axes_row, (name, panels) in zip(axes, rows):
        top, left, side = centre_crop_box(panels[0][1].shape, crop_px, multiple)
        for ax, (label, image, value) in zip(axes_row, panels):
            ax.imshow(image[top:top + side, left:left + side], interpolation="nearest")
            title = f"{name}: {label}" if ax is axes_row[0] else label
            ax.set_title(title if value is None else f"{title}\n{value:.2f} dB", fontsize=7)
        for ax in axes_row:
            ax.set_axis_off()
    return fig


def benchmark_results(
    set_root: Path | None,
    methods_at: Callable[[int], Sequence[SRMethod]],
    scales: Sequence[int],
    method_names: Sequence[str],
    *,
    limit: int = 0,
    crop_px: int = 0,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(means, per_image)`` of ``methods_at(scale)`` on a benchmark set in the benchmark convention.

    When ``set_root`` is None or has no ``HR`` folder, ``means`` holds one "not run" row per
    ``method_names`` x ``scales`` and ``per_image`` is empty. Scales whose ``LR_bicubic/X<s>`` folder
    is missing get "not run" rows too.
    """
    if set_root is None or not (Path(set_root) / "HR").is_dir():
        where = "absent" if set_root is None else f"{set_root} has no HR folder"
        return not_run_rows(method_names, scales, f"benchmark set {where}"), pd.DataFrame()
    frames, missing = [], []
    for scale in scales:
        if not (Path(set_root) / "LR_bicubic" / f"X{scale}").is_dir():
            missing.append(scale)
            continue
        pairs = benchmark_eval_pairs(Path(set_root), scale, limit=limit, crop_px=crop_px)
        frames.append(evaluate(methods_at(scale), pairs, BENCHMARK_CONVENTION))
    per_image = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    means = summarise(per_image) if frames else pd.DataFrame()
    if missing:
        means = pd.concat([means, not_run_rows(method_names, missing, f"no LR_bicubic/X<s> in {set_root}")],
                          ignore_index=True)
    return means, per_image


def bicubic_classic_rows(pairs: Sequence[EvalPair]) -> pd.DataFrame:
    """Set5 bicubic by the classic route (Y, float resize, shave = scale) beside the published values."""
    rows = []
    for pair in pairs:
        result = bicubic_baseline(pair.hr, pair.scale, channel="y", shave=pair.scale)
        rows.append({"scale": pair.scale, "image": pair.name, "psnr_db": result.psnr_db, "ssim": result.ssim})
    frame = pd.DataFrame(rows)
    if frame.empty:
        return frame
    table = frame.groupby("scale", sort=False)[["psnr_db", "ssim"]].mean().reset_index()
    table["published_psnr_db"] = [PUBLISHED_SET5_BICUBIC.get(s, (math.nan,))[0] for s in table["scale"]]
    table["published_ssim"] = [PUBLISHED_SET5_BICUBIC.get(s, (math.nan, math.nan))[1] for s in table["scale"]]
    table.insert(1, "method", "Bicubic (classic route: Y resized in float)")
    return table


def degradation_table(degraded: DegradedSet) -> pd.DataFrame:
    """One row per image of a track: the generator's parameters (synthetic) or the input file (real)."""
    if degraded.kind == "real":
        return pd.DataFrame([{"track": degraded.track, "image": n, "kind": "real", "file": str(p)}
                             for n, p in degraded.files.items()])
    return pd.DataFrame([{"image": n, "kind": "synthetic", **p.as_dict()} for n, p in degraded.params.items()])


def runtime_table(means: pd.DataFrame, budget: pd.DataFrame) -> pd.DataFrame:
    """Runtime per image and per output megapixel beside each method's parameters and training budget."""
    runtime = means[["scale", "method", "runtime_s", "ms_per_output_mpx", "images"]]
    table = runtime.merge(budget, on=["scale", "method"], how="left")
    return table.astype({c: "Int64" for c in _COUNT_COLUMNS if c in table.columns})


def figure_rows(pairs: Sequence[EvalPair], outputs: Mapping[tuple[str, str], np.ndarray], per_image: pd.DataFrame,
                methods: Sequence[str], names: Sequence[str], *, input_label: str
                ) -> list[tuple[str, list[tuple[str, np.ndarray, float | None]]]]:
    """Rows of :func:`comparison_figure`: the LR input enlarged, each method's output with its PSNR, HR."""
    values = per_image.set_index(["method", "image"])["psnr_db"]
    by_name = {p.name: p for p in pairs}
    rows = []
    for name in names:
        pair = by_name[name]
        panels: list[tuple[str, np.ndarray, float | None]] = [
            (input_label, nearest_enlarged(pair.lr, pair.hr.shape[0] // pair.lr.shape[0]), None)]
        panels += [(m, outputs[(m, name)], float(values[(m, name)])) for m in methods]
        rows.append((name, panels + [("HR", pair.hr, None)]))
    return rows


def psnr_summary(per_image: pd.DataFrame, methods: Sequence[str], names: Sequence[str]) -> str:
    """``"image: A 25.10 dB, B 25.30 dB; ..."`` for figure captions."""
    values = per_image.set_index(["method", "image"])["psnr_db"]
    return "; ".join(f"{name}: " + ", ".join(f"{m} {values[(m, name)]:.2f} dB" for m in methods) for name in names)


def nearest_enlarged(image: np.ndarray, scale: int) -> np.ndarray:
    """``image`` enlarged ``scale`` times by pixel repetition (how LR inputs are shown)."""
    return np.repeat(np.repeat(image, scale, axis=0), scale, axis=1)


def _residual_option(network: str, enabled: bool) -> dict[str, bool]:
    """``{"bicubic_residual": enabled}`` when the builder of ``network`` takes that argument, else ``{}``."""
    parameters = inspect.signature(NETWORKS[network]).parameters
    return {"bicubic_residual": enabled} if "bicubic_residual" in parameters else {}


def _div2k_lr_files(data: SRData, degradation: str) -> dict[str, Path] | None:
    """LR files of ``degradation`` for the DIV2K evaluation images, or None when that folder is absent."""
    if data.div2k_root is None or data.cropped:
        return None
    try:
        pairs = div2k_pairs(data.div2k_root, "valid", degradation, [int(n) for n in data.evaluation.names])  # type: ignore[arg-type]
    except FileNotFoundError:
        return None
    return {p.name: p.lr_paths[0] for p in pairs}


def _first(paths: list[Path], n: int) -> list[Path]:
    chosen = paths[:n] if n else paths
    if not chosen:
        raise FileNotFoundError("no DIV2K HR images found")
    return chosen


MIN_TRAIN_SIDE_PX = 8
"""Smallest side of a training HR image: one LR pixel at x8 (the pyramid of the x8 chain)."""

MIN_EVAL_SIDE_PX = 40
"""Smallest side of an evaluation HR image: SSIM's 11-pixel window inside the x8 DIV2K shave of 14 px per
border (39 px), as a multiple of 8."""


def _image_set(files: Mapping[str, Path], crop_px: int, min_side: int = MIN_TRAIN_SIDE_PX,
               role: str = "training") -> ImageSet:
    images = {}
    for name, path in files.items():
        image = read_image(path, min_size=min_side, needed_for=f"{role} images of the x2/x4/x8 experiments")
        if crop_px:
            top, left, side = centre_crop_box(image.shape, crop_px, 8)
            image = np.ascontiguousarray(image[top:top + side, left:left + side])
        images[name] = image
    return ImageSet.from_images(images)
