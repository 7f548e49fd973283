"""Our reimplementation of MultiGrasp (Redmon and Angelova 2015; thesis Section 2.1, Fig. 2.1, Table 2.1).

An AlexNet-style network reads the RG-D image (blue replaced by depth, :func:`~graspsr_lib.grasp.crop.rgd_input`)
of the 360 crop resized to 224 and divides it into a 7 x 7 grid. Each cell predicts

* a grasp probability ``z`` (a heatmap; target 1 when the centre of a positive rectangle lies in the
  cell, binary cross-entropy over all cells), and
* one grasp ``(tx, ty, sin 2 theta, cos 2 theta, w, h)``: the centre as offsets in the cell (sigmoid,
  in cells), the doubled angle (a parallel-jaw grasp is symmetric under pi) and the sizes in cells;
  squared error, on cells holding a positive only (one positive of the cell drawn per visit).

The top grasp is that of the most probable cell; multigrasp output (Fig. 2.9) is the ``k`` most probable
cells after rotated-rectangle NMS (:func:`~graspsr_lib.grasp.inference.non_maximum_suppression`).

Differences from the paper, all parameters of :class:`MultiGraspConfig`: trained from scratch (no
ImageNet weights) at a channel ``width_mult`` for CPU profiles, batch norm after each convolution
(``batch_norm``), and 1 x 1 convolutions in place of the fully connected layers (the paper's layers
read one 7 x 7 x 256 map, so this is the same grid with shared weights per cell). Augmentation: the
seeded crop jitter of :func:`~graspsr_lib.grasp.crop.training_crop` and random left-right and
top-bottom flips, the rectangles transformed with the image.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from graspsr_lib.common.cache import Cache, CacheKey
from graspsr_lib.common.precision import resolve_bf16
from graspsr_lib.grasp.backbones import check_width, scaled_channels
from graspsr_lib.grasp.baseline_training import (
    PreloadedSample,
    cached_training,
    check_crop,
    check_indices,
    detections_from,
    flip_crop,
    load_checkpoint,
    preload,
    random_training_crop,
    resize_crop,
    save_checkpoint,
    training_key,
)
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.crop import CROP_SIZE_PX, RESIZED_SIZE_PX, rgd_input
from graspsr_lib.grasp.inference import Detections, non_maximum_suppression
from graspsr_lib.grasp.rectangles import corners_to_grasp

KIND = "baseline/multigrasp"
"""The checkpoint kind and model-cache kind of a trained model (entries ``<cache>/baseline/multigrasp/<key>/``)."""
CELL_OUTPUTS = 7
"""Per cell: ``z`` logit, ``tx``, ``ty`` (logits of the offsets), ``sin 2 theta``, ``cos 2 theta``, ``w``, ``h``."""
STRIDE_PX = 32
"""Input pixels per grid cell (the network's total stride)."""


@dataclass(frozen=True)
class MultiGraspConfig:
    """Everything that decides a trained MultiGrasp model (recorded with it and hashed for the cache)."""

    seed: int = 0
    epochs: int = 20
    batch_size: int = 32
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    width_mult: float = 0.25
    head_channels: int = 256
    batch_norm: bool = True
    input_size: int = RESIZED_SIZE_PX
    crop_size: int = CROP_SIZE_PX
    max_jitter_px: int = 40
    flips: bool = True
    coord_weight: float = 5.0
    channels_last: bool = True
    bf16: bool | str = "auto"

    def __post_init__(self) -> None:
        # resolved here (CPU: "auto" is bf16 only with native bf16) so as_dict() and the cache key hold it
        object.__setattr__(self, "bf16", resolve_bf16(self.bf16, name="MultiGraspConfig.bf16"))
        check_width(self.width_mult)
        if self.input_size % STRIDE_PX or self.input_size < STRIDE_PX:
            raise ValueError(f"input_size: expected a multiple of {STRIDE_PX} pixels, got {self.input_size}")
        for name in ("epochs", "batch_size", "head_channels", "crop_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")

    @property
    def grid(self) -> int:
        """Cells per side (7 at 224)."""
        return self.input_size // STRIDE_PX

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _conv(c_in: int, c_out: int, kernel: int, stride: int, batch_norm: bool) -> list[nn.Module]:
    layers: list[nn.Module] = [nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=kernel // 2, bias=not batch_norm)]
    if batch_norm:
        layers.append(nn.BatchNorm2d(c_out))
    return layers + [nn.ReLU(inplace=True)]


class MultiGraspNet(nn.Module):
    """AlexNet layout (conv 11/4, pool, conv 5, pool, conv 3 x 3, pool; channels 64-192-384-256-256 times
    ``width_mult``), padded for a ``H / 32`` grid, then two 1 x 1 layers: ``head_channels`` and 7 outputs.

    ``forward(x (N, 3, H, W))`` -> ``(N, 7, H / 32, W / 32)`` raw outputs (see :data:`CELL_OUTPUTS`).
    """

    def __init__(self, width_mult: float, head_channels: int, batch_norm: bool) -> None:
        super().__init__()
        c1, c2, c3, c4 = (scaled_channels(c, width_mult) for c in (64, 192, 384, 256))
        pool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.features = nn.Sequential(
            *_conv(3, c1, 11, 4, batch_norm), pool,
            *_conv(c1, c2, 5, 1, batch_norm), nn.MaxPool2d(kernel_size=3, stride=2, padding=1),
            *_conv(c2, c3, 3, 1, batch_norm), *_conv(c3, c4, 3, 1, batch_norm), *_conv(c4, c4, 3, 1, batch_norm),
            nn.MaxPool2d(kernel_size=3, stride=2, padding=1),
        )
        self.head = nn.Sequential(
            nn.Conv2d(c4, head_channels, kernel_size=1), nn.ReLU(inplace=True),
            nn.Conv2d(head_channels, CELL_OUTPUTS, kernel_size=1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))


def network_input(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """float32 ``(3, S, S)``: the RG-D image (per-image depth min-max) shifted and scaled to about [-2, 2]."""
    return ((rgd_input(rgb, depth) - 0.5) / 0.25).transpose(2, 0, 1)


def cell_targets(
    positives: np.ndarray, grid: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Targets of one crop from its positives ``(P, 4, 2)`` in input pixels.

    Returns ``occupied (grid, grid)`` bool, ``grasp (grid, grid, 6)`` float32 ``[dx, dy, sin 2t, cos 2t,
    w, h]`` (offsets in ``[0, 1)`` of the cell, sizes in cells) and ``weight (grid, grid)`` (1 where a
    grasp target is set). A cell holding several centres takes one of them, drawn from ``rng``.
    """
    occupied = np.zeros((grid, grid), dtype=bool)
    target = np.zeros((grid, grid, 6), dtype=np.float32)
    grasps = corners_to_grasp(positives) if len(positives) else np.zeros((0, 5))
    cells = np.floor(grasps[:, :2] / STRIDE_PX).astype(np.int64)
    inside = ((cells >= 0) & (cells < grid)).all(axis=1)
    grasps, cells = grasps[inside], cells[inside]
    for index in rng.permutation(len(grasps)):  # the last one written to a cell wins: a random one
        x, y, theta, w, h = grasps[index]
        column, row = cells[index]
        occupied[row, column] = True
        target[row, column] = [
            x / STRIDE_PX - column, y / STRIDE_PX - row, np.sin(2 * theta), np.cos(2 * theta),
            w / STRIDE_PX, h / STRIDE_PX,
        ]
    return occupied, target, occupied.astype(np.float32)


def decode(outputs: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Grasps ``(N, G*G, 5)`` in input pixels and probabilities ``(N, G*G)`` from outputs ``(N, 7, G, G)``.

    Cells are in row-major order; angles ``theta = atan2(sin 2t, cos 2t) / 2`` in ``[0, pi)``; sizes at
    least 1 pixel.
    """
    out = outputs.detach().float().cpu().numpy().astype(np.float64)
    n, _, grid, _ = out.shape
    rows, columns = np.meshgrid(np.arange(grid), np.arange(grid), indexing="ij")
    sigmoid = lambda v: 1.0 / (1.0 + np.exp(-v))  # noqa: E731
    x = (columns + sigmoid(out[:, 1])) * STRIDE_PX
    y = (rows + sigmoid(out[:, 2])) * STRIDE_PX
    theta = np.mod(0.5 * np.arctan2(out[:, 3], out[:, 4]), np.pi)
    w = np.maximum(out[:, 5] * STRIDE_PX, 1.0)
    h = np.maximum(out[:, 6] * STRIDE_PX, 1.0)
    grasps = np.stack([x, y, theta, w, h], axis=-1).reshape(n, grid * grid, 5)
    return grasps, sigmoid(out[:, 0]).reshape(n, grid * grid)


def multigrasp_loss(
    outputs: torch.Tensor, occupied: torch.Tensor, target: torch.Tensor, weight: torch.Tensor, coord_weight: float
) -> torch.Tensor:
    """Mean over the batch of: BCE of ``z`` summed over cells + ``coord_weight`` x squared grasp error on
    occupied cells. Shapes: outputs ``(N, 7, G, G)``, occupied/weight ``(N, G, G)``, target ``(N, G, G, 6)``."""
    outputs = outputs.float()
    n = outputs.shape[0]
    heat = F.binary_cross_entropy_with_logits(outputs[:, 0], occupied, reduction="sum")
    predicted = torch.cat([torch.sigmoid(outputs[:, 1:3]), outputs[:, 3:7]], dim=1).permute(0, 2, 3, 1)
    coord = (((predicted - target) ** 2).sum(dim=-1) * weight).sum()
    return (heat + coord_weight * coord) / n


class MultiGraspModel:
    """A trained MultiGrasp network with its config; ``name`` is how tables label it."""

    name = "MultiGrasp (ours)"

    def __init__(self, config: MultiGraspConfig, network: MultiGraspNet, training_seconds: float = 0.0) -> None:
        self.config = config
        self.network = network.eval()
        self.training_seconds = training_seconds

    def _forward(self, batch: torch.Tensor) -> torch.Tensor:
        memory_format = torch.channels_last if self.config.channels_last else torch.contiguous_format
        network = self.network.eval().to(memory_format=memory_format)
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.config.bf16):
            return network(batch.contiguous(memory_format=memory_format))

    def detect(self, rgb: np.ndarray, depth: np.ndarray, k: int = 5) -> Detections:
        """Up to ``k`` grasps of a square crop, most probable cell first, in the crop's pixels.

        ``rgb`` uint8 ``(S, S, 3)``, ``depth`` float32 ``(S, S)`` metres (0 = hole); the crop is resized
        to ``config.input_size`` inside and the grasps scaled back.
        """
        rgb, depth = check_crop(rgb, depth)
        rgb, depth, scale = resize_crop(rgb, depth, self.config.input_size)
        outputs = self._forward(torch.from_numpy(network_input(rgb, depth))[None])
        grasps, probability = decode(outputs)
        kept = non_maximum_suppression(grasps[0], probability[0], k=k)
        return detections_from(grasps[0][kept], probability[0][kept], scale)

    def save(self, path: Path) -> None:
        save_checkpoint(
            path, KIND, self.config.as_dict(),
            {"state": self.network.state_dict(), "training_seconds": self.training_seconds},
        )

    @classmethod
    def load(cls, path: Path, config: MultiGraspConfig | None = None) -> MultiGraspModel:
        """Read a :meth:`save` file; ``ValueError`` for a Lenz (or other) checkpoint or, when ``config``
        is given, a model trained with another config."""
        data = load_checkpoint(path, KIND, None if config is None else config.as_dict())
        stored = MultiGraspConfig(**data["config"])
        network = build_network(stored)
        network.load_state_dict(data["state"])
        return cls(stored, network, float(data.get("training_seconds", 0.0)))


def build_network(config: MultiGraspConfig) -> MultiGraspNet:
    """A freshly initialised network (weights drawn from ``torch.manual_seed(config.seed)``)."""
    torch.manual_seed(config.seed)
    return MultiGraspNet(config.width_mult, config.head_channels, config.batch_norm)


def _batch(
    samples: Sequence[PreloadedSample], config: MultiGraspConfig, rng: np.random.Generator
) -> tuple[torch.Tensor, ...]:
    images, occupied, targets, weights = [], [], [], []
    for sample in samples:
        crop = random_training_crop(
            sample, rng, size=config.crop_size, output_size=config.input_size, max_jitter_px=config.max_jitter_px
        )
        horizontal, vertical = (rng.random(2) < 0.5) if config.flips else (False, False)
        rgb, depth, (positives,) = flip_crop(
            crop.rgb, crop.depth, [crop.positives], horizontal=bool(horizontal), vertical=bool(vertical)
        )
        cells, target, weight = cell_targets(positives, config.grid, rng)
        images.append(network_input(rgb, depth))
        occupied.append(cells)
        targets.append(target)
        weights.append(weight)
    return (
        torch.from_numpy(np.stack(images)),
        torch.from_numpy(np.stack(occupied).astype(np.float32)),
        torch.from_numpy(np.stack(targets)),
        torch.from_numpy(np.stack(weights)),
    )


def train_multigrasp(
    dataset: CornellDataset, indices: Sequence[int], config: MultiGraspConfig, *, progress: bool = True
) -> MultiGraspModel:
    """Train on the images ``dataset[indices]`` (Adam, cosine learning rate, ``config.epochs`` passes).

    Deterministic per ``config.seed`` (weights, crop jitter, flips, order, target draws) on one machine
    and thread count. ``progress`` prints one line per epoch.
    """
    positions = check_indices(dataset, indices)
    start = time.perf_counter()
    samples = [preload(dataset[int(i)], size=config.crop_size, max_jitter_px=config.max_jitter_px) for i in positions]
    network = build_network(config)
    memory_format = torch.channels_last if config.channels_last else torch.contiguous_format
    network = network.to(memory_format=memory_format).train()
    optimizer = torch.optim.Adam(network.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    steps_per_epoch = -(-len(samples) // config.batch_size)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=config.epochs * steps_per_epoch)
    rng = np.random.default_rng(config.seed)
    for epoch in range(config.epochs):
        order = rng.permutation(len(samples))
        total = 0.0
        for first in range(0, len(order), config.batch_size):
            images, occupied, targets, weights = _batch([samples[i] for i in order[first : first + config.batch_size]], config, rng)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=config.bf16):
                outputs = network(images.contiguous(memory_format=memory_format))
            loss = multigrasp_loss(outputs, occupied, targets, weights, config.coord_weight)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            schedule.step()
            total += float(loss.detach()) * len(images)
        if progress:
            print(f"MultiGrasp epoch {epoch + 1}/{config.epochs}: loss {total / len(samples):.4f} "
                  f"({time.perf_counter() - start:.0f} s)", flush=True)
    return MultiGraspModel(config, network.to(memory_format=torch.contiguous_format).eval(), time.perf_counter() - start)


def multigrasp_key(dataset: CornellDataset, indices: Sequence[int], config: MultiGraspConfig) -> CacheKey:
    """The model-cache key of :func:`cached_multigrasp` (kind :data:`KIND`, the code of this module's import
    closure; see :func:`~graspsr_lib.grasp.baseline_training.training_key`)."""
    return training_key(KIND, config.as_dict(), dataset, indices, entry=__name__)


def cached_multigrasp(
    dataset: CornellDataset, indices: Sequence[int], config: MultiGraspConfig, cache_dir: Cache | Path
) -> MultiGraspModel:
    """:func:`train_multigrasp` once per cache key (config, ordered images, file contents, seed, packages and the code
    fingerprint of this module's import closure); later calls load the entry's checkpoint.

    ``cache_dir``: the model cache (a :class:`~graspsr_lib.common.cache.Cache` or its root folder, e.g.
    ``paths.cache_dir()``); the entry is ``<root>/baseline/multigrasp/<key>/``.
    """
    return cached_training(
        multigrasp_key(dataset, indices, config), cache_dir,
        train=lambda: train_multigrasp(dataset, indices, config, progress=False),
        load=lambda path: MultiGraspModel.load(path, config),
        save=lambda model, path: model.save(path),
    )
