"""Run by ``torch.distributed.run`` from ``tests/common/test_distributed.py`` (not a test module).

``python -m torch.distributed.run --nproc_per_node N tests/common/ddp_worker.py MODE OUT.json [ARGS]``:

* ``grads CORNELL``: one detector step's loss and gradients (global batch 3 split 2/1, GlobalBatchNorm)
  -> rank 0 writes ``{"loss", "grads": {name: list}}``; env ``GRADS_DTYPE=float64``: the model in float64;
* ``folds PHOTOS``: the fold scheduler trains 4 tiny SR modules (seeds 0..3) over the ranks -> rank 0
  writes each fold's rank, fingerprint and losses;
* ``fail``: rank 1 raises ``ValueError("rank 1 failed on purpose")`` while rank 0 waits in a collective.
"""
from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from graspsr_lib.common import distributed  # noqa: E402

TINY_DETECTOR = {"backbone": "darknet19", "input_size": 224, "width_mult": 0.125}


def _smooth_loss():
    """The thesis loss less its two discontinuous parts: the probability term, whose target is the Jaccard
    index of the box at the argmax angle class (at initialisation the class logits are nearly equal, so
    float rounding flips argmaxes), and the Jaccard-thresholded ignoring of empty slots. Either makes
    gradients of two float-rounding-close forwards differ by far more than rounding."""
    from graspsr_lib.grasp.loss import LossConfig

    return LossConfig(lambda_prob=0.0, noobj_ignore_jaccard=None)


def detector_step(cornell: Path) -> tuple[float, dict[str, torch.Tensor]]:
    """Loss and gradients of the one step of epoch 0 on 3 images (global batch 3: split 2/1 over two
    ranks), by the training code's own ``_epoch``, in this process's context (one process or DDP)."""
    from graspsr_lib.grasp import training
    from graspsr_lib.grasp.cornell import CornellDataset

    ctx = distributed.context()
    images = training.load_images(CornellDataset.from_root(cornell), progress=False)
    spec = training.DetectorSpec(**TINY_DETECTOR)
    config = training.TrainConfig(epochs=1, batch_size=3, learning_rate=1e-3, loss=_smooth_loss())
    model = spec.build(0).to(memory_format=torch.channels_last)
    if os.environ.get("GRADS_DTYPE") == "float64":  # the accurate reference (the input is cast to it)
        model = model.double()
    wrapped = distributed.wrap_model(model, ctx)
    optimizer = torch.optim.SGD(model.parameters(), lr=0.0)  # the gradients stay in .grad after the step
    row, losses = training._epoch(wrapped, optimizer, images[:3], spec, config, 0, False, ctx)
    if row["train_images"] != 3 or len(losses) != 1:
        raise AssertionError(f"expected one batch of 3 scorable images, got {row}")
    return losses[0], {n: p.grad.detach().clone() for n, p in distributed.unwrap(wrapped).named_parameters()}


def fold_job(photos: Path, seed: int, tag: str) -> dict:
    """One tiny SR training (10 iterations, seed ``seed``) alone on this rank, in a fresh work folder named
    by ``tag``, the launcher's rank, the seed and the process id."""
    from graspsr_lib.sr.train_command import photographs, training_pairs
    from graspsr_lib.sr.training import TrainConfig, train_module

    config = TrainConfig(network="dncnn", network_kwargs={"depth": 3, "width": 4}, scale=1, batch_size=4, patch=8,
                         iterations=10, lr=1e-3, lr_milestones=(), threads=1, checkpoint_every=10, seed=seed)
    pairs = training_pairs(photographs(str(photos)), 1, seed)
    work = Path(os.environ["FOLD_WORK"]) / f"{tag}_rank{os.environ.get('RANK', '0')}_seed{seed}_{os.getpid()}"
    if work.exists():
        raise AssertionError(f"{work}: fold trained twice")
    module = train_module(config, pairs, workdir=work, progress=False)
    return {"seed": seed, "rank": int(os.environ.get("RANK", "0")), "fingerprint": module.fingerprint,
            "history": module.history, "world_size_seen": distributed.context().world_size}


def main() -> int:
    mode, out = sys.argv[1], Path(sys.argv[2])
    ctx = distributed.init_from_env("cpu")
    try:
        if mode == "grads":
            loss, grads = detector_step(Path(sys.argv[3]))
            if ctx.is_main:
                out.write_text(json.dumps({"loss": loss, "world_size": ctx.world_size,
                                           "grads": {k: v.flatten().tolist() for k, v in grads.items()}}))
        elif mode == "folds":
            photos = Path(sys.argv[3])
            results = distributed.run_scheduled([0, 1, 2, 3], lambda seed: fold_job(photos, seed, "scheduled"), ctx)
            if ctx.is_main:
                with distributed.local_only():  # the serial reference, alone on rank 0
                    serial = [fold_job(photos, seed, "serial") for seed in [0, 1, 2, 3]]
                out.write_text(json.dumps({"scheduled": results, "serial": serial}))
        elif mode == "fail":
            if ctx.rank == 1:
                raise ValueError("rank 1 failed on purpose")
            distributed.barrier(ctx)  # never completes: rank 1 is gone
        else:
            raise ValueError(f"mode {mode!r}: expected grads, folds or fail")
        distributed.barrier(ctx)
    finally:
        distributed.shutdown(ctx)
    return 0


if __name__ == "__main__":
    sys.exit(main())
