"""The SR modules of ``04_div2k_sr`` (Chapter III, trained on the photographs), found by their cache keys.

04 builds its :class:`~graspsr_lib.sr.experiments.SRSettings` and :class:`~graspsr_lib.sr.experiments.SRData`
from its parameters; :func:`settings_from_parameters` and :func:`photo_data` do the same from 04's parameters
in the profile (:func:`graspsr_lib.runner.profiles.notebook_parameters`), so the modules asked for here have
the keys 04 gives them: reused when 04 ran, else trained exactly as 04 would (and then reused by 04). Only
the modules the x2 and x4 front ends need are asked for: EDSR x2 and x4, and EMBSR's EDSR-PP modules
``sr2to1`` and ``sr4to2``.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from graspsr_lib.sr import experiments as sx
from graspsr_lib.sr.embsr import train_pyramid_modules
from graspsr_lib.sr.training import TrainedModule

SR_NOTEBOOK = "04_div2k_sr"
"""The notebook whose parameters decide the photograph-trained modules."""
SETTINGS_PARAMETERS: tuple[str, ...] = (
    "seed", "sr_blocks", "sr_width", "sr_res_scale", "pyramid_variant", "bicubic_residual", "dn_blocks", "dn_width",
    "dncnn_depth", "dncnn_width", "vdsr_depth", "vdsr_width", "srcnn_channels", "batch_size", "patch", "iterations",
    "lr", "lr_step_fraction", "lr_decay", "fine_tune_iterations", "fine_tune_lr", "dn_iterations", "precision",
    "channels_last",
    "n_validation_images", "validate_every", "srcnn_lr", "x8_patch", "keep_best", "threads",
    "sequential_retraining", "recycle_pyramid", "self_ensemble", "edsr_budget", "single_networks_at_x8", "tile",
    "overlap",
)
"""The parameters of :data:`SR_NOTEBOOK` that decide its settings (all of them must be given)."""
DATA_PARAMETERS: tuple[str, ...] = ("seed", "n_train_images", "n_eval_images", "n_validation_images", "grey_training")
"""The parameters of :data:`SR_NOTEBOOK` that decide its data."""
MODULE_NAMES: tuple[str, ...] = ("edsr_x2", "edsr_x4", "sr2to1", "sr4to2")
"""The modules the front ends use."""


def _require(parameters: Mapping[str, Any], names: tuple[str, ...]) -> None:
    missing = [n for n in names if n not in parameters]
    if missing:
        raise KeyError(f"{SR_NOTEBOOK} parameters: missing {missing}; expected all of {list(names)}")


def settings_from_parameters(parameters: Mapping[str, Any]) -> sx.SRSettings:
    """04's settings from its parameter values (the construction of the notebook's first cell)."""
    _require(parameters, SETTINGS_PARAMETERS)
    p = parameters
    return sx.SRSettings(
        sr_blocks=p["sr_blocks"], sr_width=p["sr_width"], sr_res_scale=p["sr_res_scale"],
        pyramid_variant=p["pyramid_variant"], bicubic_residual=p["bicubic_residual"], dn_blocks=p["dn_blocks"],
        dn_width=p["dn_width"], dncnn_depth=p["dncnn_depth"], dncnn_width=p["dncnn_width"],
        vdsr_depth=p["vdsr_depth"], vdsr_width=p["vdsr_width"], srcnn_channels=tuple(p["srcnn_channels"]),
        batch_size=p["batch_size"], patch=p["patch"], iterations=p["iterations"], lr=p["lr"],
        lr_step_fraction=p["lr_step_fraction"], lr_decay=p["lr_decay"],
        fine_tune_iterations=p["fine_tune_iterations"], fine_tune_lr=p["fine_tune_lr"],
        dn_iterations=p["dn_iterations"] or None,
        bf16=sx.training_bf16(p["precision"]), channels_last=p["channels_last"],
        validation_images=p["n_validation_images"], validate_every=p["validate_every"], srcnn_lr=p["srcnn_lr"],
        x8_patch=p["x8_patch"], keep_best=p["keep_best"], threads=p["threads"] or None, seed=p["seed"],
        sequential_retraining=p["sequential_retraining"], recycle_pyramid=p["recycle_pyramid"],
        self_ensemble=p["self_ensemble"],
        edsr_budget=p["edsr_budget"], single_networks_at_x8=p["single_networks_at_x8"], tile=p["tile"],
        overlap=p["overlap"])


DRY_RUN_NETWORK = {"sr_blocks": 1, "sr_width": 8}
"""A dry run's SR network size: one iteration of every training (:meth:`SRSettings.for_dry_run`) on networks
small enough that scoring every front end on a few 360 crops stays within minutes even under the paper profile."""


def dry_run_settings(settings: sx.SRSettings) -> sx.SRSettings:
    """``settings`` for a dry run: :meth:`~graspsr_lib.sr.experiments.SRSettings.for_dry_run` at
    :data:`DRY_RUN_NETWORK` (its modules are new, never 04's)."""
    return dataclasses.replace(settings.for_dry_run(), **DRY_RUN_NETWORK)


def photo_data(parameters: Mapping[str, Any], data_dir: Path | None, *, dry_run: bool = False) -> sx.SRData:
    """04's training and evaluation photographs (:func:`graspsr_lib.sr.experiments.load_sr_data`); a dry run
    takes 04's dry-run data (one training and one evaluation image, centred crops, no held-apart image)."""
    _require(parameters, DATA_PARAMETERS)
    p = parameters
    if dry_run:
        return sx.load_sr_data(data_dir, n_train=1, n_eval=1, seed=p["seed"], n_validation=0,
                               grey_training=p["grey_training"], train_crop_px=sx.DRY_RUN_TRAIN_CROP_PX,
                               eval_crop_px=sx.DRY_RUN_EVAL_CROP_PX)
    return sx.load_sr_data(data_dir, n_train=p["n_train_images"], n_eval=p["n_eval_images"], seed=p["seed"],
                           n_validation=p["n_validation_images"], grey_training=p["grey_training"])


def photo_modules(data: sx.SRData, settings: sx.SRSettings, cache_root: Path, *, device: str = "cpu",
                  progress: bool = True) -> dict[str, TrainedModule]:
    """:data:`MODULE_NAMES` under the keys 04 gives them (``cache_root``: 04's ``<cache>/sr_modules``)."""
    common: dict[str, Any] = {"cache_root": cache_root, "progress": progress, "device": device}
    modules = {f"edsr_x{s}": sx.train_single_network("edsr", s, data, settings, **common) for s in (2, 4)}
    modules.update(train_pyramid_modules(data.train, settings.embsr_config(), ("sr2to1", "sr4to2"), **common))
    return modules
