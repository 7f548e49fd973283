"""Can a row learn at all? Fit a few training images and report the steps to a top-1 accuracy (issue 11, item 1).

Before any budget is spent on a Table 2.1 row, its detector must be able to fit a small training set: trained
on ``n`` images without augmentation (their label-free evaluation crops, :func:`~graspsr_lib.grasp.training.
evaluation_samples`), the top-1 grasp of every one of them must become correct by the rectangle metric
(Jaccard 25%, angle < 30 degrees), scored on the same crops in eval mode (running batch-norm statistics, as
at test time). A row that cannot do this in a few hundred steps will not learn the rendered dataset in 20
epochs either; it failed this way, at the trivial baseline, before :mod:`graspsr_lib.grasp.initialisation`.

:func:`fit_images` trains with the training code's own step (:func:`~graspsr_lib.grasp.training.train_step`:
the same input, targets, loss and optimiser), Adam at a constant learning rate, batches drawn from a
generator seeded by ``seed``; :func:`bar_images` makes synthetic training images (a bright bar on a dark
textured table, one grasp across it) for tests that need no dataset.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import cv2
import numpy as np
import torch

from graspsr_lib.grasp.augment import AugmentConfig
from graspsr_lib.grasp.rectangles import grasp_to_corners
from graspsr_lib.grasp.training import (
    DetectorSpec,
    LoadedImage,
    TrainConfig,
    accuracy,
    evaluation_samples,
    make_optimizer,
    predict_top1,
    train_step,
)


class FitResult(NamedTuple):
    """``reached``: the target was met; ``steps``: Adam steps taken (the first check that met it, else all);
    ``curve``: ``(step, accuracy %)`` at every check; ``final_accuracy``: the last check's accuracy (%)."""

    reached: bool
    steps: int
    curve: list[tuple[int, float]]
    final_accuracy: float


def bar_images(n: int, *, seed: int = 0) -> list[LoadedImage]:
    """``n`` synthetic 640 x 480 Cornell-like images, each a bright bar on a dark textured table with one
    positive grasp across it (60 x 24 pixels, angle and position drawn from ``seed``, centre inside the
    centred 360 crop) and no negatives; depth 1 m with the bar at 0.96 m."""
    if n < 1:
        raise ValueError(f"n: expected at least one image, got {n}")
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        rgb = (rng.random((480, 640, 3)) * 50).astype(np.uint8)
        cx, cy = 320.0 + rng.uniform(-110, 110), 240.0 + rng.uniform(-110, 110)
        theta = rng.uniform(0.0, math.pi)
        grasp = np.array([cx, cy, theta, 60.0, 24.0])
        bar = grasp_to_corners(np.array([cx, cy, theta + math.pi / 2, 110.0, 30.0]))
        cv2.fillPoly(rgb, [np.round(bar - 0.5).astype(np.int32)], (230, 200, 60))
        depth = np.full((480, 640), 1.0, np.float32)
        depth[rgb[..., 1] == 200] = 0.96
        out.append(LoadedImage(1000 + i, i, rgb, depth, grasp_to_corners(grasp[None]), np.zeros((0, 4, 2))))
    return out


def step_learning_rate(step: int, steps: int, learning_rate: float, warmup_fraction: float = 0.1) -> float:
    """Learning rate of Adam step ``step`` (0-based) of ``steps``: :meth:`TrainConfig.learning_rate_at` with
    steps for epochs and ``round(warmup_fraction * steps)`` warm-up steps (at least 1)."""
    if not 0.0 <= warmup_fraction < 1.0:
        raise ValueError(f"warmup_fraction: expected in [0, 1), got {warmup_fraction}")
    schedule = TrainConfig(epochs=steps, learning_rate=learning_rate, bf16=False,
                           warmup_epochs=max(1, int(round(warmup_fraction * steps))))
    return schedule.learning_rate_at(step)


def fit_images(spec: DetectorSpec, images: Sequence[LoadedImage], *, steps: int, learning_rate: float = 2e-3,
               batch_size: int = 8, check_every: int = 25, target: float = 95.0, seed: int = 0,
               threshold: float = 0.25, warmup_fraction: float = 0.1) -> FitResult:
    """Train ``spec`` (seeded by ``seed``) on ``images`` for at most ``steps`` Adam steps and stop at the first
    check (every ``check_every`` steps, and after the last) where the top-1 accuracy (%) on the same images
    at Jaccard ``threshold`` reaches ``target``. fp32, contiguous layout, CPU.

    The learning rate follows the training's own schedule (:meth:`TrainConfig.learning_rate_at`) with the
    step budget in place of the epochs: linear warm-up over the first ``warmup_fraction`` of the steps, then
    cosine from ``learning_rate`` to 5% of it at the last step (:func:`step_learning_rate`). At a constant
    2e-3, AlexNet 224 no offset reached 93.75% at step 275 and fell back to 62.5% at step 300 (it oscillates);
    the decay that every Table 2.1 training has is what lets it settle."""
    if steps < 1 or check_every < 1 or batch_size < 1:
        raise ValueError(f"steps={steps}, check_every={check_every}, batch_size={batch_size}: expected >= 1")
    samples = [s for s in evaluation_samples(images, spec.input_size) if s.scorable]
    if not samples:
        raise ValueError("images: none has a positive rectangle inside the evaluation crop")
    config = TrainConfig(epochs=1, batch_size=batch_size, learning_rate=learning_rate, seed=seed,
                         augment=AugmentConfig.none(), bf16=False, channels_last=False)
    model = spec.build(seed)
    optimizer = make_optimizer(model, config)
    rng = np.random.default_rng(seed)
    curve: list[tuple[int, float]] = []
    size = min(batch_size, len(samples))
    for step in range(1, steps + 1):
        model.train()
        for group in optimizer.param_groups:
            group["lr"] = step_learning_rate(step - 1, steps, learning_rate, warmup_fraction)
        chosen = rng.choice(len(samples), size=size, replace=False)
        train_step(model, optimizer, [samples[int(i)] for i in chosen], spec.channels, config, device="cpu")
        if step % check_every == 0 or step == steps:
            grasps = predict_top1(model, samples, spec.channels, channels_last=False)
            score = accuracy(grasps, samples)[0][float(threshold)]
            curve.append((step, score))
            if score >= target:
                return FitResult(True, step, curve, score)
    return FitResult(False, steps, curve, curve[-1][1])
