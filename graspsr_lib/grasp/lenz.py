"""Our reimplementation of Lenz et al.'s two-stage grasp detector (thesis Section 2.1, Table 2.1 row [15]).

Stage 1, candidates: a sliding window over the crop (working frame ``config.input_size``, the 360 crop at
scale 1): centres on a ``stride_px`` grid, ``n_angles`` opening angles over ``[0, pi)``, opening widths
``w`` at quantiles of the training positives and the plate length ``h`` at their median. As Lenz
restricted the search with a background-subtracted mask, centres may be restricted to
:func:`foreground_mask` (no background image exists here: the table is a plane fitted to the depth).

Stage 2, ranking: each candidate's RGB-D patch is resampled in the rectangle's own frame (opening along
the patch's columns, plate along its rows) to ``patch_px`` x ``patch_px`` pixels of R, G, B and relative
depth (depth minus the patch median, in units of ``depth_scale_m``), standardised with the training
statistics, and scored by a small MLP (``hidden`` units, ReLU) trained with binary cross-entropy.

Differences from Lenz et al. (all :class:`LenzConfig` parameters): their network read 24 x 24 patches
of YUV, depth and surface normals and was pretrained as a sparse auto-encoder, with a small first-pass
network pruning candidates for a larger second one; ours reads R, G, B and depth, is trained directly
(no pretraining, one network). Training data: the labelled positives and negatives of each image plus
sliding-window candidates mined from the same image (``mined_negatives_per_image`` that match no
positive with Jaccard above 0.1 within 30 degrees; ``mined_positives_per_image`` that match one with
Jaccard above 0.4; both drawn from :data:`MINING_POOL` random candidates of the image), so the classifier sees the background windows it has to rank at test time. Each
patch is also used flipped along either axis (a parallel-jaw grasp is symmetric).
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from graspsr_lib.common.cache import Cache, CacheKey
from graspsr_lib.grasp.baseline_training import (
    cached_training,
    check_crop,
    check_indices,
    detections_from,
    load_checkpoint,
    resize_crop,
    save_checkpoint,
    training_key,
)
from graspsr_lib.grasp.cornell import CornellDataset
from graspsr_lib.grasp.crop import CROP_SIZE_PX, crop_sample, evaluation_crop
from graspsr_lib.grasp.inference import Detections, non_maximum_suppression
from graspsr_lib.grasp.metric import best_jaccard_within_angle
from graspsr_lib.grasp.rectangles import corners_to_grasp, grasp_to_corners

KIND = "baseline/lenz"
"""The checkpoint kind and model-cache kind of a trained model (entries ``<cache>/baseline/lenz/<key>/``)."""
CHANNELS = 4
"""Patch channels: R, G, B in [0, 1] and relative depth."""
NMS_POOL = 500
"""Highest-scoring candidates passed to NMS (the rest cannot be among the top ``k``)."""
MINING_POOL = 400
"""Sliding-window candidates of a training image drawn (seeded) to mine extra positives and negatives from."""


@dataclass(frozen=True)
class LenzConfig:
    """Everything that decides a trained Lenz model (recorded with it and hashed for the cache)."""

    seed: int = 0
    epochs: int = 10
    batch_size: int = 256
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    hidden: tuple[int, ...] = (200, 50)
    patch_px: int = 24
    input_size: int = CROP_SIZE_PX
    stride_px: int = 12
    n_angles: int = 12
    width_quantiles: tuple[float, ...] = (0.2, 0.5, 0.8)
    foreground_mask: bool = True
    min_height_m: float = 0.006
    colour_threshold: float = 40.0
    depth_scale_m: float = 0.02
    mined_negatives_per_image: int = 8
    mined_positives_per_image: int = 4
    flips: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        object.__setattr__(self, "width_quantiles", tuple(float(q) for q in self.width_quantiles))
        for name in ("epochs", "batch_size", "patch_px", "input_size", "stride_px", "n_angles"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")
        if not self.width_quantiles or not all(0.0 <= q <= 1.0 for q in self.width_quantiles):
            raise ValueError(f"width_quantiles: expected fractions in [0, 1], got {self.width_quantiles}")

    def as_dict(self) -> dict[str, Any]:
        return {key: list(value) if isinstance(value, tuple) else value for key, value in asdict(self).items()}


def foreground_mask(
    rgb: np.ndarray, depth: np.ndarray, *, min_height_m: float, colour_threshold: float
) -> np.ndarray:
    """``(S, S)`` bool: pixels that differ from the table, our stand-in for Lenz's background subtraction.

    The table is the plane ``depth = a x + b y + c`` fitted by least squares to the valid depth (> 0),
    refitted twice on the pixels within 1 cm of it. A pixel is foreground when it stands more than
    ``min_height_m`` above that plane, or when its colour is farther than ``colour_threshold`` (RGB
    Euclidean, 0-255) from the median colour of the table and it is not below the plane (so the floor
    beside a table does not count). A 3 x 3 opening removes isolated pixels.
    """
    side = rgb.shape[0]
    rows, columns = np.mgrid[0:side:4, 0:side:4]
    samples = depth[rows, columns].astype(np.float64)
    valid = samples > 0
    design = np.stack([columns.ravel(), rows.ravel(), np.ones(columns.size)], axis=1)
    keep = valid.ravel()
    if keep.sum() < 3:
        return np.ones((side, side), dtype=bool)
    for _ in range(3):
        coefficients, *_ = np.linalg.lstsq(design[keep], samples.ravel()[keep], rcond=None)
        keep = valid.ravel() & (np.abs(design @ coefficients - samples.ravel()) < 0.01)
        if keep.sum() < 3:
            break
    full_rows, full_columns = np.mgrid[0:side, 0:side]
    plane = coefficients[0] * full_columns + coefficients[1] * full_rows + coefficients[2]
    height = np.where(depth > 0, plane - depth, 0.0)
    table = (np.abs(height) < 0.01) & (depth > 0)
    reference = np.median(rgb[table], axis=0) if table.any() else np.median(rgb.reshape(-1, 3), axis=0)
    colour_distance = np.linalg.norm(rgb.astype(np.float64) - reference, axis=-1)
    mask = (height > min_height_m) | ((colour_distance > colour_threshold) & (height > -min_height_m))
    return cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)


def sliding_window(
    side: int, *, stride_px: int, n_angles: int, widths: np.ndarray, plate_length: float, mask: np.ndarray | None
) -> np.ndarray:
    """Candidate grasps ``(M, 5)`` ``[x, y, theta, w, h]`` in a ``side``-pixel crop.

    Centres at ``stride_px / 2 + i * stride_px`` on both axes, kept where ``mask`` (``(side, side)`` bool,
    optional) is true at the centre pixel (all of them when none is); for each centre every angle
    ``j * pi / n_angles`` and every width, with plate length ``plate_length``.
    """
    axis = np.arange(stride_px / 2.0, side, stride_px)
    ys, xs = np.meshgrid(axis, axis, indexing="ij")
    centres = np.stack([xs.ravel(), ys.ravel()], axis=1)
    if mask is not None:
        inside = mask[centres[:, 1].astype(int), centres[:, 0].astype(int)]
        if inside.any():
            centres = centres[inside]
    angles = np.arange(n_angles) * np.pi / n_angles
    widths = np.asarray(widths, dtype=np.float64)
    c, a, w = np.meshgrid(np.arange(len(centres)), angles, widths, indexing="ij")
    c, a, w = c.ravel(), a.ravel(), w.ravel()
    return np.stack([centres[c, 0], centres[c, 1], a, w, np.full_like(w, plate_length)], axis=1)


def patch_features(
    rgb: np.ndarray, depth: np.ndarray, grasps: np.ndarray, *, patch_px: int, depth_scale_m: float
) -> torch.Tensor:
    """``(M, 4, P, P)`` float32 patches of grasps ``(M, 5)`` in the rectangle's frame (``P = patch_px``).

    Patch column ``i`` runs along the opening (``p0 -> p1``), row ``j`` along the plate (``p1 -> p2``),
    sampled bilinearly at pixel centres. Channels: R, G, B / 255 and ``(depth - median) / depth_scale_m``
    clipped to [-3, 3], the median over the patch's valid (> 0) depth; holes take the median.
    """
    side = rgb.shape[0]
    image = torch.from_numpy(np.concatenate([rgb.astype(np.float32) / 255.0, depth[..., None]], axis=-1))
    image = image.permute(2, 0, 1)[None]
    g = torch.from_numpy(np.asarray(grasps, dtype=np.float32))
    steps = (torch.arange(patch_px, dtype=torch.float32) + 0.5) / patch_px - 0.5
    u = steps[None, None, :] * g[:, 3, None, None]  # along the opening (columns)
    v = steps[None, :, None] * g[:, 4, None, None]  # along the plate (rows)
    cos, sin = torch.cos(g[:, 2])[:, None, None], torch.sin(g[:, 2])[:, None, None]
    x = g[:, 0, None, None] + u * cos + v * sin
    y = g[:, 1, None, None] - u * sin + v * cos
    grid = torch.stack([2.0 * x / side - 1.0, 2.0 * y / side - 1.0], dim=-1)  # (M, P, P, 2)
    m = len(g)
    sampled = F.grid_sample(
        image, grid.reshape(1, m * patch_px, patch_px, 2), mode="bilinear", padding_mode="border", align_corners=False
    )
    patches = sampled[0].reshape(CHANNELS, m, patch_px, patch_px).permute(1, 0, 2, 3).contiguous()
    d = patches[:, 3]
    valid = d > 0
    median = torch.where(valid, d, torch.nan).flatten(1).nanmedian(dim=1).values.nan_to_num(0.0)
    relative = torch.where(valid, d - median[:, None, None], torch.zeros_like(d)) / depth_scale_m
    patches[:, 3] = relative.clamp(-3.0, 3.0)
    return patches


class LenzNet(nn.Module):
    """MLP on flattened patches: ``4 P^2`` -> ``hidden`` (ReLU) -> 1 logit. ``(M, 4, P, P)`` -> ``(M,)``."""

    def __init__(self, patch_px: int, hidden: Sequence[int]) -> None:
        super().__init__()
        sizes = [CHANNELS * patch_px * patch_px, *hidden]
        layers: list[nn.Module] = []
        for a, b in zip(sizes, sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU(inplace=True)]
        self.layers = nn.Sequential(*layers, nn.Linear(sizes[-1], 1))
        self.register_buffer("mean", torch.zeros(sizes[0]))
        self.register_buffer("std", torch.ones(sizes[0]))

    def forward(self, patches: torch.Tensor) -> torch.Tensor:
        return self.layers((patches.flatten(1) - self.mean) / self.std)[:, 0]


class LenzModel:
    """A trained Lenz detector: its candidate sizes (from the training positives) and ranking network."""

    name = "Lenz (ours)"

    def __init__(
        self, config: LenzConfig, network: LenzNet, widths: np.ndarray, plate_length: float,
        training_seconds: float = 0.0,
    ) -> None:
        self.config = config
        self.network = network.eval()
        self.widths = np.asarray(widths, dtype=np.float64)
        self.plate_length = float(plate_length)
        self.training_seconds = training_seconds

    def candidates(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Stage 1: sliding-window grasps ``(M, 5)`` in the working frame (``config.input_size`` crop)."""
        cfg = self.config
        mask = (
            foreground_mask(rgb, depth, min_height_m=cfg.min_height_m, colour_threshold=cfg.colour_threshold)
            if cfg.foreground_mask else None
        )
        return sliding_window(
            rgb.shape[0], stride_px=cfg.stride_px, n_angles=cfg.n_angles, widths=self.widths,
            plate_length=self.plate_length, mask=mask,
        )

    def score(self, rgb: np.ndarray, depth: np.ndarray, grasps: np.ndarray) -> np.ndarray:
        """Stage 2: grasp probability ``(M,)`` of grasps ``(M, 5)`` in the working frame."""
        if len(grasps) == 0:
            return np.zeros(0)
        patches = patch_features(rgb, depth, grasps, patch_px=self.config.patch_px, depth_scale_m=self.config.depth_scale_m)
        with torch.no_grad():
            return torch.sigmoid(self.network.eval()(patches)).double().numpy()

    def detect(self, rgb: np.ndarray, depth: np.ndarray, k: int = 5) -> Detections:
        """Up to ``k`` grasps of a square crop, most probable first, after NMS, in the crop's pixels.

        ``rgb`` uint8 ``(S, S, 3)``, ``depth`` float32 ``(S, S)`` metres (0 = hole); resized to
        ``config.input_size`` inside and the grasps scaled back.
        """
        rgb, depth = check_crop(rgb, depth)
        rgb, depth, scale = resize_crop(rgb, depth, self.config.input_size)
        grasps = self.candidates(rgb, depth)
        probability = self.score(rgb, depth, grasps)
        pool = np.argsort(-probability, kind="stable")[:NMS_POOL]
        kept = pool[non_maximum_suppression(grasps[pool], probability[pool], k=k)]
        return detections_from(grasps[kept], probability[kept], scale)

    def save(self, path: Path) -> None:
        save_checkpoint(
            path, KIND, self.config.as_dict(),
            {
                "state": self.network.state_dict(), "widths": self.widths.tolist(),
                "plate_length": self.plate_length, "training_seconds": self.training_seconds,
            },
        )

    @classmethod
    def load(cls, path: Path, config: LenzConfig | None = None) -> LenzModel:
        """Read a :meth:`save` file; ``ValueError`` for a MultiGrasp (or other) checkpoint or, when
        ``config`` is given, a model trained with another config."""
        data = load_checkpoint(path, KIND, None if config is None else config.as_dict())
        stored = LenzConfig(**data["config"])
        network = LenzNet(stored.patch_px, stored.hidden)
        network.load_state_dict(data["state"])
        return cls(stored, network, np.array(data["widths"]), data["plate_length"], float(data["training_seconds"]))


def _training_patches(
    model: LenzModel, rgb: np.ndarray, depth: np.ndarray, positives: np.ndarray, negatives: np.ndarray,
    rng: np.random.Generator,
) -> tuple[torch.Tensor, np.ndarray]:
    """Patches and labels (1 = grasp) of one crop: labelled rectangles plus mined sliding-window ones."""
    cfg = model.config
    labelled = [corners_to_grasp(r) for r in (positives, negatives) if len(r)]
    grasps = np.concatenate(labelled) if labelled else np.zeros((0, 5))
    labels = np.r_[np.ones(len(positives)), np.zeros(len(negatives))]
    candidates = model.candidates(rgb, depth)
    candidates = candidates[rng.permutation(len(candidates))[:MINING_POOL]]
    if len(positives) and len(candidates):
        best = np.max(
            [best_jaccard_within_angle(grasp_to_corners(candidates), [p[None]] * len(candidates)) for p in positives],
            axis=0,
        )
        for chosen, count, label in (
            (np.flatnonzero(best < 0.1), cfg.mined_negatives_per_image, 0.0),
            (np.flatnonzero(best > 0.4), cfg.mined_positives_per_image, 1.0),
        ):
            picked = rng.permutation(chosen)[:count]
            grasps = np.concatenate([grasps, candidates[picked]])
            labels = np.r_[labels, np.full(len(picked), label)]
    patches = patch_features(rgb, depth, grasps, patch_px=cfg.patch_px, depth_scale_m=cfg.depth_scale_m)
    return patches, labels


def _with_flips(patches: torch.Tensor, labels: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
    """The patches and their flips along the opening, the plate and both (4 x as many)."""
    flipped = [patches, patches.flip(-1), patches.flip(-2), patches.flip(-1, -2)]
    return torch.cat(flipped), np.tile(labels, 4)


def train_lenz(
    dataset: CornellDataset, indices: Sequence[int], config: LenzConfig, *, progress: bool = True
) -> LenzModel:
    """Train on the evaluation crops of ``dataset[indices]`` (Adam, cosine learning rate).

    Candidate widths are the ``width_quantiles`` of the training positives' opening widths and the plate
    length their median (working-frame pixels). Deterministic per ``config.seed`` on one machine.
    """
    positions = check_indices(dataset, indices)
    start = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    crops = []
    for index in positions:
        sample = dataset[int(index)]
        rgb = sample.load_rgb()
        window = evaluation_crop(rgb.shape[:2], output_size=config.input_size)
        crops.append(crop_sample(rgb, sample.load_depth(), sample.positives, sample.negatives, window))
    sizes = np.concatenate([corners_to_grasp(c.positives) for c in crops if len(c.positives)] or [np.zeros((0, 5))])
    if len(sizes) == 0:
        raise ValueError("indices: no training image has a positive rectangle inside its crop")
    model = LenzModel(
        config, LenzNet(config.patch_px, config.hidden),
        np.quantile(sizes[:, 3], config.width_quantiles), float(np.median(sizes[:, 4])),
    )
    parts = [_training_patches(model, c.rgb, c.depth, c.positives, c.negatives, rng) for c in crops]
    patches = torch.cat([p for p, _ in parts])
    labels = np.concatenate([y for _, y in parts])
    if config.flips:
        patches, labels = _with_flips(patches, labels)
    targets = torch.from_numpy(labels.astype(np.float32))
    network = model.network
    flat = patches.flatten(1)
    network.mean.copy_(flat.mean(dim=0))
    network.std.copy_(flat.std(dim=0).clamp_min(1e-3))
    network.train()
    optimizer = torch.optim.Adam(network.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    steps = config.epochs * -(-len(patches) // config.batch_size)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=steps)
    for epoch in range(config.epochs):
        order = torch.from_numpy(rng.permutation(len(patches)))
        total = 0.0
        for first in range(0, len(order), config.batch_size):
            batch = order[first : first + config.batch_size]
            loss = F.binary_cross_entropy_with_logits(network(patches[batch]), targets[batch])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            schedule.step()
            total += float(loss.detach()) * len(batch)
        if progress:
            print(f"Lenz epoch {epoch + 1}/{config.epochs}: loss {total / len(patches):.4f} "
                  f"({len(patches)} patches, {time.perf_counter() - start:.0f} s)", flush=True)
    model.network.eval()
    model.training_seconds = time.perf_counter() - start
    return model


def lenz_key(dataset: CornellDataset, indices: Sequence[int], config: LenzConfig) -> CacheKey:
    """The model-cache key of :func:`cached_lenz` (kind :data:`KIND`, the code of this module's import
    closure; see :func:`~graspsr_lib.grasp.baseline_training.training_key`)."""
    return training_key(KIND, config.as_dict(), dataset, indices, entry=__name__)


def cached_lenz(dataset: CornellDataset, indices: Sequence[int], config: LenzConfig,
                cache_dir: Cache | Path) -> LenzModel:
    """:func:`train_lenz` once per cache key (config, ordered images, file contents, seed, packages and the code
    fingerprint of this module's import closure); later calls load the entry's checkpoint.

    ``cache_dir``: the model cache (a :class:`~graspsr_lib.common.cache.Cache` or its root folder, e.g.
    ``paths.cache_dir()``); the entry is ``<root>/baseline/lenz/<key>/``.
    """
    return cached_training(
        lenz_key(dataset, indices, config), cache_dir,
        train=lambda: train_lenz(dataset, indices, config, progress=False),
        load=lambda path: LenzModel.load(path, config),
        save=lambda model, path: model.save(path),
    )
