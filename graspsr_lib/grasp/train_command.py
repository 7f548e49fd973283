"""``graspsr train detector``: one detector training from a JSON config, alone or under ``torchrun``.

``torchrun --nproc_per_node N -m graspsr_lib train detector --config cfg.json --cornell DIR --run-dir RUN``
joins the process group (:func:`graspsr_lib.common.distributed.init_from_env`: gloo on CPU, nccl on CUDA)
and calls :func:`graspsr_lib.grasp.training.train_detector`, which then runs data parallel with the
config's ``batch_size`` as the global batch. Rank 0 writes ``RUN/last.pt`` (resume), ``RUN/model.pt``
(the selected detector) and ``RUN/training.json`` (record with seed, world size and backend, history and
the loss of every step). The config file holds ``{"spec": {DetectorSpec fields}, "train_config":
{TrainConfig fields, "augment": {...}, "loss": {...}}}``; absent fields take their defaults.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from graspsr_lib.common import distributed
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.grasp.augment import AugmentConfig
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.detector import save_checkpoint
from graspsr_lib.grasp.loss import LossConfig
from graspsr_lib.grasp.training import MODEL_NAME, RECORD_NAME, DetectorSpec, TrainConfig, load_images, train_detector


def read_config_file(path: Path, sections: tuple[str, ...]) -> dict[str, Any]:
    """The JSON object in ``path`` with only ``sections`` as top-level keys (each an object);
    ``ValueError`` naming the file otherwise."""
    try:
        values = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"--config {path}: unreadable ({error}); expected a JSON object") from None
    if not isinstance(values, dict) or set(values) - set(sections) or not all(isinstance(v, dict) for v in values.values()):
        raise ValueError(f"--config {path}: expected a JSON object with the sections {list(sections)} "
                         f"(each an object), got keys {sorted(values) if isinstance(values, dict) else type(values).__name__}")
    return values


def detector_config(values: dict[str, Any], where: str) -> tuple[DetectorSpec, TrainConfig]:
    """``(spec, config)`` from the ``spec`` and ``train_config`` sections (``TypeError`` naming ``where``
    and the unknown field)."""
    if "spec" not in values:
        raise ValueError(f"{where}: the 'spec' section (DetectorSpec fields, e.g. backbone, input_size) is missing")
    train = dict(values.get("train_config", {}))
    try:
        spec = DetectorSpec(**values["spec"])
        if "augment" in train:
            train["augment"] = AugmentConfig(**train["augment"])
        if "loss" in train:
            train["loss"] = LossConfig(**train["loss"])
        return spec, TrainConfig(**train)
    except TypeError as error:
        raise ValueError(f"{where}: {error}") from None


def _dataset(args: argparse.Namespace, ctx: distributed.DistContext) -> CornellDataset:
    """The Cornell-format dataset of ``--cornell`` or ``--rendered`` (rank 0 renders it, the others wait)."""
    if args.cornell is not None:
        return CornellDataset.from_root(args.cornell)
    if args.rendered is None:
        raise ValueError("train detector: give the data, --cornell DIR or --rendered smoke|default|paper")
    from graspsr_lib.robot.rendered_dataset import RenderedDatasetParams, build_rendered_dataset

    params = RenderedDatasetParams.named(args.rendered)
    if ctx.is_main:
        build_rendered_dataset(params, progress=False)
    distributed.barrier(ctx)
    return CornellDataset.from_root(build_rendered_dataset(params, progress=False))


def run_train_detector(args: argparse.Namespace) -> int:
    """The ``train detector`` subcommand (see the module docstring); returns the exit status."""
    if args.photos is not None:
        raise ValueError("train detector: --photos is the SR data; give --cornell DIR or --rendered SIZE")
    spec, config = detector_config(read_config_file(args.config, ("spec", "train_config")), f"--config {args.config}")
    ctx = distributed.init_from_env(args.device)
    try:
        device = _rank_device(args.device, ctx)
        dataset = _dataset(args, ctx)
        if args.val_images >= len(dataset):
            raise ValueError(f"--val-images {args.val_images}: expected fewer than the {len(dataset)} images")
        cut = len(dataset) - args.val_images
        images = load_images(dataset, depth=spec.channels == "rgd", progress=False)
        result = train_detector(spec, images[:cut], images[cut:], config, args.run_dir, device=device,
                                progress=ctx.is_main, stop_after=args.stop_after)
        if ctx.is_main:
            record = {**result.record, "data": str(args.cornell or f"rendered:{args.rendered}")}
            save_checkpoint(result.model, Path(args.run_dir) / MODEL_NAME, extra={"record": record})
            atomic_write_text(Path(args.run_dir) / RECORD_NAME, json.dumps(
                {"record": record, "history": result.history.to_dict("records")}, indent=1, default=float))
            print(f"trained {spec.label()} for {record['epochs_done']} epochs on {ctx.world_size} process(es); "
                  f"results in {args.run_dir}")
        distributed.barrier(ctx)
    finally:
        distributed.shutdown(ctx)
    return 0


def _rank_device(device: str, ctx: distributed.DistContext) -> str:
    """``cuda`` -> ``cuda:LOCAL_RANK`` under torchrun; anything else unchanged."""
    import os

    if ctx.active and device == "cuda":
        return f"cuda:{int(os.environ.get('LOCAL_RANK', '0'))}"
    return device
