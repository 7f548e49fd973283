"""``graspsr train sr``: one SR module training from a JSON config, alone or under ``torchrun``.

``torchrun --nproc_per_node N -m graspsr_lib train sr --config cfg.json --photos embedded --run-dir RUN``
joins the process group (gloo on CPU, nccl on CUDA) and calls :func:`graspsr_lib.sr.training.train_module`,
data parallel with the config's ``batch_size`` as the global batch. The config file holds
``{"train_config": {sr TrainConfig fields}}``. Training pairs: each photograph (the package's embedded
photographs, or every PNG/JPEG of a folder, sorted by name) cropped to a multiple of the scale is the
target; its LR input is the MATLAB-bicubic downscale (scale > 1) or, for a scale-1 denoiser, the target
plus Gaussian noise of sigma :data:`DENOISER_SIGMA` (seeded by the config's seed). Rank 0 writes
``RUN/checkpoint.pt`` (resume), ``RUN/module/`` (:func:`~graspsr_lib.sr.training.save_module`) and
``RUN/result.json`` (seed, world size, backend, loss of every iteration).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from graspsr_lib.common import distributed
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.grasp.train_command import _rank_device, read_config_file
from graspsr_lib.sr.patches import ImagePair, pairs_fingerprint
from graspsr_lib.sr.training import TrainConfig, save_module, train_module

DENOISER_SIGMA = 15.0
"""Grey levels (of 255): the noise of the scale-1 pairs."""
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
RESULT_FILE = "result.json"


def photographs(source: str) -> list[tuple[str, np.ndarray]]:
    """``[(name, uint8 (H, W, 3))]`` of ``source``: ``"embedded"`` or a folder of images."""
    if source == "embedded":
        from graspsr_lib.sr.embedded import embedded_names, load_embedded

        return [(name, load_embedded(name)) for name in embedded_names(colour_only=True)]
    from graspsr_lib.sr.datasets import read_image

    folder = Path(source)
    files = sorted(p for p in folder.glob("*") if p.suffix.lower() in IMAGE_SUFFIXES) if folder.is_dir() else []
    if not files:
        raise ValueError(f"--photos {source}: expected 'embedded' or a folder holding PNG/JPEG images")
    return [(p.name, read_image(p)) for p in files]


def training_pairs(photos: list[tuple[str, np.ndarray]], scale: int, seed: int) -> list[ImagePair]:
    """``(lr, target)`` uint8 pairs of ``photos`` at ``scale`` (see the module docstring)."""
    from graspsr_lib.sr.resize import imresize_uint8

    rng = np.random.default_rng(seed)
    pairs = []
    for _, image in photos:
        h, w = (image.shape[0] // scale) * scale, (image.shape[1] // scale) * scale
        target = np.array(image[:h, :w], dtype=np.uint8, order="C")  # a writable copy
        if scale == 1:
            lr = np.clip(target + rng.normal(0.0, DENOISER_SIGMA, target.shape), 0, 255).round().astype(np.uint8)
        else:
            lr = imresize_uint8(target, 1.0 / scale)
        pairs.append((lr, target))
    return pairs


def run_train_sr(args: argparse.Namespace) -> int:
    """The ``train sr`` subcommand (see the module docstring); returns the exit status."""
    if args.cornell is not None or args.rendered is not None:
        raise ValueError("train sr: --cornell/--rendered are detector data; give --photos embedded|DIR")
    if args.photos is None:
        raise ValueError("train sr: give the data, --photos embedded or --photos DIR")
    values = read_config_file(args.config, ("train_config",))
    try:
        config = TrainConfig.from_dict(values.get("train_config", {}))
    except TypeError as error:
        raise ValueError(f"--config {args.config}: {error}") from None
    photos = photographs(args.photos)
    pairs = training_pairs(photos, config.scale, config.seed)
    ctx = distributed.init_from_env(args.device)
    try:
        module = train_module(config, pairs, workdir=args.run_dir, progress=ctx.is_main,
                              names=[name for name, _ in photos], stop_after=args.stop_after,
                              device=_rank_device(args.device, ctx))
        if ctx.is_main:
            run_dir = Path(args.run_dir)
            save_module(module, run_dir / "module")
            atomic_write_text(run_dir / RESULT_FILE, json.dumps({
                "fingerprint": module.fingerprint, "data_fingerprint": pairs_fingerprint(pairs),
                "seed": config.seed, "distributed": module.distributed, "iterations_done": module.iterations_done,
                "history": module.history}, indent=1) + "\n")
            print(f"trained {config.network} x{config.scale} for {module.iterations_done} iterations on "
                  f"{ctx.world_size} process(es); results in {run_dir}")
        distributed.barrier(ctx)
    finally:
        distributed.shutdown(ctx)
    return 0
