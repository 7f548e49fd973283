"""Chapter III experiments as functions: settings, data and training of ``04_div2k_sr`` and ``05_ntire2018_tracks``.

* :class:`SRSettings`: every knob of a profile (network sizes, schedule, inference) and the
  :class:`~graspsr_lib.sr.training.TrainConfig` of each network built from it.
* :func:`load_sr_data`: DIV2K (train HR for training, validation HR for evaluation) when present under
  the data folder, else the embedded photographs split by :func:`~graspsr_lib.sr.embedded.embedded_split`;
  the two sides never share an image (:func:`check_disjoint`).
* Training: :func:`train_sr_models` (Table 3.1), :func:`train_denoisers` (Table 3.2), and
  :func:`graspsr_lib.sr.embsr.train_track` for tracks 2 and 3; everything through the module cache,
  so a notebook reuses what another trained with the same settings and data. :func:`track_inputs`:
  the degraded x4 inputs of tracks 2 and 3 (real or synthetic, ``shift_factor`` for a harder setting);
  :func:`denoiser_draws`: further degradation draws of the training images for the denoisers.

Evaluation (protocols, pairs, methods, scoring) is :mod:`graspsr_lib.sr.evaluation`; tables
:mod:`graspsr_lib.sr.tables`; verdicts by the noise rule :mod:`graspsr_lib.sr.verdicts`; figures
:mod:`graspsr_lib.sr.figures`.
"""
from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from graspsr_lib.common.cache import KEY_FILE
from graspsr_lib.common.precision import resolve_bf16
from graspsr_lib.sr.datasets import find_div2k_root, read_image
from graspsr_lib.sr.embedded import EMBEDDED_PHOTOS, embedded_names, embedded_split
from graspsr_lib.sr.embsr import (
    DegradedSet,
    EMBSRConfig,
    ImageSet,
    pyramid_pairs,
    real_track_inputs,
    recipe_fingerprint,
    step_fingerprint,
    synthetic_track_inputs,
    train_denoiser,
    train_track1,
)
from graspsr_lib.sr.tracks import is_grey
from graspsr_lib.sr.figures import centre_crop_box
from graspsr_lib.sr.networks import NETWORKS
from graspsr_lib.sr.patches import ImagePair
from graspsr_lib.sr.protocol import Rounding
from graspsr_lib.sr.training import MODULE_FILE, MODULE_KIND, TrainConfig, TrainedModule, cached_module

SCALES: tuple[int, ...] = (2, 4, 8)
"""Scales of Table 3.1."""

DENOISER_METHODS: dict[str, tuple[str, bool]] = {
    "DnCNN": ("dncnn", False),
    "DnResNet": ("dnresnet", False),
    "DnCNN (aligned)": ("dncnn", True),
    "DnResNet (aligned)": ("dnresnet", True),
}
"""Table 3.2 rows: method name (as the thesis) -> (network, trained on registered pairs)."""

DRY_RUN_TRAIN_CROP_PX = 128
"""Dry runs train on one centred crop of this side (its x8 input still holds a 16 px patch)."""

DRY_RUN_EVAL_CROP_PX = 112
"""Dry runs evaluate on one centred crop of this side (its registered x4 input still holds an SSIM window
after the 6 px shave of Table 3.2)."""

Budget = Literal["chain", "module"]

PRECISIONS = ("auto", "fp32", "bf16")
"""Values of the notebooks' ``precision`` parameter."""


def training_bf16(precision: str, *, device: str = "cpu") -> bool:
    """Whether training runs in bfloat16 autocast: ``"bf16"`` yes, ``"fp32"`` no, ``"auto"`` only where bf16
    is native (:func:`graspsr_lib.common.precision.resolve_bf16`: on a CPU with avx512_bf16 / AMX, since
    emulated bf16 is several times slower than fp32; on a CUDA device that supports it)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {list(PRECISIONS)}, got {precision!r}")
    return resolve_bf16(precision, device=device, name="precision")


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
    ``fine_tune_iterations`` at ``fine_tune_lr`` for recycled and re-trained modules; ``dn_iterations``
    per training of a denoiser (DnCNN, DnResNet: Table 3.2 and the tracks' ``dn_*``), ``None`` for
    ``iterations`` (the thesis trains every module alike). SRCNN and VDSR
    work at HR resolution on ``2 * patch`` pixel patches. ``edsr_budget``: the EDSR baseline at scale s
    is trained for the iterations of the EMBSR chain at s (``"chain"``: x2 one, x4 two, x8 three
    long trainings plus the re-trainings; with ``recycle_pyramid`` one long training plus a fine-tuning per
    coarser level) or of one module (``"module"``). ``recycle_pyramid``: EMBSR's ``sr4to2`` and ``sr8to4``
    are fine-tuned from the next finer module instead of trained long
    (:attr:`graspsr_lib.sr.embsr.EMBSRConfig.recycle_pyramid`; off in the thesis). ``single_networks_at_x8``:
    also train SRCNN and VDSR at x8 (the thesis has none). ``keep_best``: with ``validation_images``,
    every module keeps the weights of its best validation point (:attr:`TrainConfig.keep_best`).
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
    dn_iterations: int | None = None
    bf16: bool = False
    seed: int = 0
    sequential_retraining: bool = True
    recycle_pyramid: bool = False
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
    keep_best: bool = True

    def __post_init__(self) -> None:
        if self.edsr_budget not in ("chain", "module"):
            raise ValueError(f"edsr_budget must be 'chain' or 'module', got {self.edsr_budget!r}")
        if self.dn_iterations is not None and (isinstance(self.dn_iterations, bool)
                                               or not isinstance(self.dn_iterations, int) or self.dn_iterations < 1):
            raise ValueError(f"dn_iterations must be an integer >= 1 or None (= iterations), got {self.dn_iterations!r}")
        if not 0 < self.lr_step_fraction <= 1:
            raise ValueError(f"lr_step_fraction must be in (0, 1], got {self.lr_step_fraction!r}")
        object.__setattr__(self, "srcnn_channels", tuple(int(c) for c in self.srcnn_channels))

    def for_dry_run(self) -> SRSettings:
        """One iteration of every training at these model sizes, on batches of 2 patches of 16 px, no ensemble."""
        return dataclasses.replace(self, iterations=1, fine_tune_iterations=1, dn_iterations=None, batch_size=2,
                                   patch=16, self_ensemble=False, validation_images=0, x8_patch=16)

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def schedule(self, iterations: int) -> tuple[tuple[int, float], ...]:
        """``lr_milestones`` of a training of ``iterations``: the decay after ``lr_step_fraction`` of it."""
        step = round(iterations * self.lr_step_fraction)
        return ((step, self.lr * self.lr_decay),) if 1 <= step < iterations else ()

    def train_config(self, network: str, *, scale: int = 1, iterations: int | None = None) -> TrainConfig:
        """The :class:`TrainConfig` of ``network`` (``edsr_pp``, ``edsr``, ``srcnn``, ``vdsr``, ``dncnn``,
        ``dnresnet``) at ``scale`` for ``iterations`` (default ``self.iterations``, ``self.dn_iterations`` for
        the denoisers when set)."""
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
        if iterations is not None:
            n = iterations
        elif network in ("dncnn", "dnresnet") and self.dn_iterations is not None:
            n = self.dn_iterations
        else:
            n = self.iterations
        lr = self.srcnn_lr if network == "srcnn" else self.lr
        milestones = tuple((i, r * lr / self.lr) for i, r in self.schedule(n))
        return TrainConfig(network=network, network_kwargs=kwargs, scale=scale, batch_size=self.batch_size,
                           patch=patch, iterations=n, lr=lr, lr_milestones=milestones, seed=self.seed,
                           bf16=self.bf16, checkpoint_every=max(1, min(1000, n)), threads=self.threads,
                           channels_last=self.channels_last, validation_images=self.validation_images,
                           validate_every=min(self.validate_every, n) if self.validation_images else 0,
                           keep_best=self.keep_best and bool(self.validation_images))

    def embsr_config(self) -> EMBSRConfig:
        return EMBSRConfig(
            sr_module=self.train_config("edsr_pp", scale=2), denoiser=self.train_config("dnresnet"),
            fine_tune_iterations=self.fine_tune_iterations, fine_tune_lr=self.fine_tune_lr,
            sequential_retraining=self.sequential_retraining, self_ensemble=self.self_ensemble,
            recycle_pyramid=self.recycle_pyramid,
            rounding=self.rounding, tile=self.tile, overlap=self.overlap)

    def edsr_iterations(self, scale: int) -> int:
        """Training iterations of the EDSR baseline at ``scale`` under ``edsr_budget``."""
        if self.edsr_budget == "module":
            return self.iterations
        levels = {2: 1, 4: 2, 8: 3}[scale]
        long_trainings = 1 if self.recycle_pyramid else levels
        retrainings = (levels - long_trainings) + (2 if scale == 8 and self.sequential_retraining else 0)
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


DN_GREY = ("every_draw", "first_draw", "none")
"""Values of the notebooks' ``dn_grey`` parameter: where the grey training photographs enter a denoiser's
training pairs. ``every_draw``: in every degradation draw, as the colour ones; ``first_draw``: in draw 0
only (the extra draws of :func:`denoiser_draws` degrade the colour photographs alone); ``none``: left out
(the held-apart validation images stay). A restorer of RGB inputs that sees many grey targets learns
R = G = B and desaturates colour inputs; one that sees only the few colour photographs over-fits them
(``docs/protocols.md``, "Denoiser training data")."""


def grey_left_out(dn_grey: str) -> bool:
    """Whether ``dn_grey`` (one of :data:`DN_GREY`) leaves the grey training photographs out altogether
    (the ``colour_only`` of :func:`graspsr_lib.sr.tracks.train_denoiser`); an error for other values."""
    if dn_grey not in DN_GREY:
        raise ValueError(f"dn_grey must be one of {list(DN_GREY)}, got {dn_grey!r}")
    return dn_grey == "none"


def train_denoisers(degraded: DegradedSet, data: SRData, settings: SRSettings, *,
                    extra_draws: Sequence[DegradedSet] = (), colour_only: bool = False,
                    cache_root: Path | None = None, progress: bool = True, device: str = "cpu"
                    ) -> dict[str, TrainedModule]:
    """The four networks of Table 3.2, keyed by the thesis's method names (:data:`DENOISER_METHODS`), each
    trained on ``degraded`` and ``extra_draws`` (:func:`denoiser_draws`), on the colour training
    photographs only with ``colour_only`` (:func:`grey_left_out`; :func:`graspsr_lib.sr.tracks.train_denoiser`)."""
    return {name: train_denoiser(settings.train_config(network), degraded, data.train, registered=registered,
                                 rounding=settings.rounding, extra_draws=extra_draws, colour_only=colour_only,
                                 cache_root=cache_root, progress=progress, device=device)
            for name, (network, registered) in DENOISER_METHODS.items()}


def track_inputs(data: SRData, track: str, *, side: Literal["train", "evaluation"], seed: int,
                 shift_factor: float = 1.0) -> DegradedSet:
    """Degraded x4 inputs of ``track`` for one side of ``data``: the real NTIRE 2018 files when DIV2K has
    them (``DIV2K_{train,valid}_LR_<track>``), else the synthetic track of
    :mod:`graspsr_lib.sr.degradations` with per-image seeds from ``seed`` and the misalignment range
    scaled by ``shift_factor`` (1: each shift component within +-``MAX_SHIFT_HR_PX`` HR px = 1 LR px).

    The real files cannot be made harder: ``shift_factor != 1`` with them is an error.
    """
    images = data.train if side == "train" else data.evaluation
    folder = real_track_folder(data, track, side=side)
    if folder is not None:
        if shift_factor != 1:
            raise ValueError(f"shift_factor = {shift_factor!r} applies to the synthetic tracks only, but the "
                             f"real NTIRE 2018 inputs {folder} are used: set shift_factor to 1")
        split = "train" if side == "train" else "valid"
        return real_track_inputs(folder.parent, split, track, images.names)  # type: ignore[arg-type]
    return synthetic_track_inputs(images, track, seed=seed, shift_factor=shift_factor)


def real_track_folder(data: SRData, track: str, *, side: Literal["train", "evaluation"]) -> Path | None:
    """The folder of the real NTIRE 2018 ``track`` inputs that :func:`track_inputs` reads for ``side``
    (``DIV2K_{train,valid}_LR_<track>`` of uncropped DIV2K data), or ``None`` (synthetic inputs)."""
    if data.div2k_root is None or data.cropped:
        return None
    folder = data.div2k_root / f"DIV2K_{'train' if side == 'train' else 'valid'}_LR_{track}"
    return folder if folder.is_dir() else None


def draw_seed(seed: int, draw: int) -> int:
    """Seed of degradation draw ``draw >= 1`` of a synthetic track (draw 0 uses ``seed`` itself)."""
    digest = hashlib.sha256(f"{seed}\0draw\0{draw}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def denoiser_draws(data: SRData, track: str, *, seed: int, draws: int, shift_factor: float = 1.0,
                   grey: str = "every_draw") -> tuple[DegradedSet, ...]:
    """The extra degradation draws of the training images a denoiser trains on (``draws - 1`` of them).

    Draw 0 is :func:`track_inputs` (training side); draws ``1 .. draws - 1`` degrade the same training
    photographs again with new kernels, noise and shifts (seeds :func:`draw_seed`), so that a denoiser
    on a few photographs cannot learn one noise pattern by heart; with ``grey`` other than ``every_draw``
    (:data:`DN_GREY`) they degrade the colour photographs only. The real NTIRE 2018 inputs have one
    degraded image per HR image: with them there are no extra draws (an empty tuple; the notebooks
    record how many draws were used).
    """
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
        raise ValueError(f"dn_draws must be an integer >= 1 (degradation draws per training image), got {draws!r}")
    grey_left_out(grey)
    if real_track_folder(data, track, side="train") is not None or draws == 1:
        return ()
    images = data.train
    if grey != "every_draw":
        colour = [n for n in images.names if not is_grey(images.images[n])]
        if not colour:
            raise ValueError(f"dn_grey = {grey!r}: every training image is grey ({images.names}); the extra draws "
                             "need a colour photograph (or set dn_grey to every_draw)")
        images = ImageSet({n: images.images[n] for n in colour},
                          recipe_fingerprint(recipe="colour images", of=images.fingerprint, names=colour))
    return tuple(synthetic_track_inputs(images, track, seed=draw_seed(seed, j), shift_factor=shift_factor)
                 for j in range(1, draws))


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


def _residual_option(network: str, enabled: bool) -> dict[str, bool]:
    """``{"bicubic_residual": enabled}`` when the builder of ``network`` takes that argument, else ``{}``."""
    parameters = inspect.signature(NETWORKS[network]).parameters
    return {"bicubic_residual": enabled} if "bicubic_residual" in parameters else {}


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
