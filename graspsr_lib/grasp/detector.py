"""The FCNN grasp detector (thesis Sections 2.2.2-2.2.4): backbone, 1 x 1 output layer, checkpoints.

``GraspDetector.forward(x)`` takes float images ``(N, 3, H, W)`` with values in [0, 1] (RGB / 255, or
the RG-D image of :func:`~graspsr_lib.grasp.crop.rgd_input`), normalises them for the backbone
(ImageNet mean and std for AlexNet and ResNet-50, none for Darknet-19) and returns the raw output
``(N, A, 5 + C, S_h, S_w)`` of :mod:`~graspsr_lib.grasp.encoding` (``A`` = 7 anchors with the offset, 1
without; ``C`` = 18 angle classes; ``S = ceil(H / 32)``). Any ``H, W >= 32`` works; ``input_size``
records the size the detector is meant for (224 or 360) and is part of its identity in checkpoints.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import torch
import torch.nn as nn

from graspsr_lib.grasp.backbones import (
    BACKBONES,
    build_features,
    check_width,
    input_normalisation,
    load_imagenet_weights,
)
from graspsr_lib.grasp.encoding import (
    BOX_CHANNELS,
    N_ANGLE_CLASSES,
    STRIDE_PX,
    THESIS_ANCHORS,
    Assignment,
    Decoded,
    GridTargets,
    check_anchors,
    decode,
    encode_targets,
    grid_shape,
)
from graspsr_lib.grasp.initialisation import init_output_layer
from graspsr_lib.common.checkpoints import CHECKPOINT_FORMAT, CheckpointError, safe_load
from graspsr_lib.common.checkpoints import save_checkpoint as save_plain_checkpoint

Channels = Literal["rgb", "rgd"]
CHANNEL_LAYOUTS: tuple[str, ...] = ("rgb", "rgd")
CHECKPOINT_KIND = "grasp_detector"
"""The ``kind`` of a detector weights file (:func:`save_checkpoint`): cached models and ``ours360.pt``."""
LEGACY_FORMAT = ("graspsr-grasp-detector", 1)
"""``(format, version)`` of detector files written before checkpoints recorded their kind (still read)."""


@dataclass(frozen=True)
class DetectorConfig:
    """What a detector is: everything a checkpoint must agree on to be loaded into it.

    ``input_size`` ``(H, W)`` pixels; ``channels`` ``"rgb"`` or ``"rgd"`` (R, G, depth);
    ``anchors`` ``(p_w, p_h)`` pairs in cell units with the offset, ``None`` without.
    """

    backbone: str
    input_size: tuple[int, int]
    channels: str
    width_mult: float
    offset: bool
    anchors: tuple[tuple[float, float], ...] | None
    n_angle_classes: int

    def as_dict(self) -> dict[str, Any]:
        """Plain values (lists for tuples) for JSON results and checkpoints."""
        values = asdict(self)
        values["input_size"] = list(self.input_size)
        values["anchors"] = None if self.anchors is None else [list(a) for a in self.anchors]
        return values

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DetectorConfig:
        anchors = values["anchors"]
        return cls(
            backbone=str(values["backbone"]),
            input_size=(int(values["input_size"][0]), int(values["input_size"][1])),
            channels=str(values["channels"]),
            width_mult=float(values["width_mult"]),
            offset=bool(values["offset"]),
            anchors=None if anchors is None else tuple((float(a[0]), float(a[1])) for a in anchors),
            n_angle_classes=int(values["n_angle_classes"]),
        )

    def describe(self) -> str:
        """One line, e.g. ``darknet19 at 360x360 RGB, width 1.0, offset with 7 anchors, 18 angle classes``."""
        h, w = self.input_size
        reparam = f"offset with {len(self.anchors)} anchors" if self.anchors is not None else "no offset"
        return (
            f"{self.backbone} at {h}x{w} {self.channels.upper()}, width {self.width_mult:g}, {reparam}, "
            f"{self.n_angle_classes} angle classes"
        )


class GraspDetector(nn.Module):
    """Feature network + 1 x 1 detection layer. Build with :func:`build_detector`.

    Attributes: ``config`` (:class:`DetectorConfig`), ``stride`` (32 input pixels per cell), ``anchors``
    (float64 ``(A, 2)`` or ``None``), ``pretrained`` (provenance of the ImageNet weights, or ``None``).
    """

    stride: int = STRIDE_PX

    def __init__(self, config: DetectorConfig) -> None:
        super().__init__()
        self.config = config
        self.features = build_features(config.backbone, config.width_mult)
        self.detection = nn.Conv2d(self.features.out_channels, self.num_anchors * self.channels_per_anchor, 1)
        init_output_layer(self.detection, num_anchors=self.num_anchors, channels_per_anchor=self.channels_per_anchor,
                          offset=config.offset)
        mean, std = input_normalisation(config.backbone)
        self.register_buffer("input_mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("input_std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)
        self.pretrained: dict[str, Any] | None = None

    @property
    def offset(self) -> bool:
        return self.config.offset

    @property
    def anchors(self) -> np.ndarray | None:
        return None if self.config.anchors is None else np.array(self.config.anchors, dtype=np.float64)

    @property
    def num_anchors(self) -> int:
        return 1 if self.config.anchors is None else len(self.config.anchors)

    @property
    def n_angle_classes(self) -> int:
        return self.config.n_angle_classes

    @property
    def channels_per_anchor(self) -> int:
        """``5 + C``: ``t_x, t_y, t_w, t_h, t_z`` and the angle-class logits."""
        return BOX_CHANNELS + self.config.n_angle_classes

    def grid_shape(self, height: int, width: int) -> tuple[int, int]:
        """``(S_h, S_w)`` for an ``height x width`` input (``ceil(H / 32)``, ``ceil(W / 32)``)."""
        return grid_shape(height, width, self.stride)

    def check_input(self, x: torch.Tensor) -> None:
        """``ValueError`` naming what was expected unless ``x`` is a finite float ``(N, 3, H >= 32, W >= 32)``."""
        layout = "RGB" if self.config.channels == "rgb" else "RG-D (R, G, depth)"
        if not isinstance(x, torch.Tensor) or not x.is_floating_point() or x.ndim != 4:
            got = f"{x.dtype} tensor of shape {tuple(x.shape)}" if isinstance(x, torch.Tensor) else type(x).__name__
            raise ValueError(f"input: expected a float tensor (N, 3, H, W) of {layout} values in [0, 1], got {got}")
        if x.shape[1] != 3:
            raise ValueError(f"input: expected 3 channels ({layout}) in (N, 3, H, W), got shape {tuple(x.shape)}")
        self.grid_shape(x.shape[2], x.shape[3])
        if not bool(torch.isfinite(x).all()):
            raise ValueError(
                f"input: contains NaN or infinite values; expected finite {layout} values in [0, 1] "
                "(fill depth holes first: crop.rgd_input maps them to 0)"
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Raw output ``(N, A, 5 + C, S_h, S_w)`` for images ``(N, 3, H, W)`` in [0, 1]."""
        self.check_input(x)
        normalised = ((x - self.input_mean) / self.input_std).to(self.detection.weight.dtype)
        features = self.features(normalised)
        out = self.detection(features)
        n, _, s_h, s_w = out.shape
        return out.reshape(n, self.num_anchors, self.channels_per_anchor, s_h, s_w)

    def decode(self, raw: torch.Tensor) -> Decoded:
        """:func:`~graspsr_lib.grasp.encoding.decode` with this detector's stride and reparametrisation."""
        return decode(raw, stride=self.stride, offset=self.offset, anchors=self.anchors)

    def encode_targets(
        self, grasps_per_image: list[np.ndarray], grid: tuple[int, int], *, assignment: Assignment = "best_anchor"
    ) -> GridTargets:
        """:func:`~graspsr_lib.grasp.encoding.encode_targets` for this detector (``grid = raw.shape[-2:]``)."""
        return encode_targets(
            grasps_per_image, grid, self.stride, offset=self.offset, anchors=self.anchors,
            assignment=assignment, n_angle_classes=self.n_angle_classes,
        )

    def describe(self) -> dict[str, Any]:
        """Config, pretrained-weights provenance, parameter count and :func:`weight_size_mb`, for results."""
        return {
            **self.config.as_dict(),
            "pretrained": self.pretrained,
            "n_parameters": sum(p.numel() for p in self.parameters()),
            "weight_size_mb": weight_size_mb(self),
        }


def build_detector(
    backbone: str,
    *,
    input_size: int | tuple[int, int],
    width_mult: float = 1.0,
    offset: bool = True,
    anchors: np.ndarray | None = None,
    n_angle_classes: int = N_ANGLE_CLASSES,
    channels: Channels = "rgb",
    pretrained: Path | None = None,
    expected_sha256: str | None = None,
) -> GraspDetector:
    """A grasp detector.

    Args:
        backbone: ``"alexnet"``, ``"darknet19"`` or ``"resnet50"``.
        input_size: the input it is meant for, ``S`` or ``(H, W)`` pixels (360: "Ours 360", 224).
        width_mult: channel multiplier in (0, 1] (CPU profiles); ImageNet weights need 1.0.
        offset: the thesis's reparametrisation (True) or direct regression ("no offset").
        anchors: ``(A, 2)`` in cell units with the offset; ``None`` means :data:`THESIS_ANCHORS` (with the
            offset) or none (without; passing anchors without the offset is an error).
        n_angle_classes: angle classes over [0, pi) (18).
        channels: ``"rgb"`` or ``"rgd"``; both are 3 channels, recorded so that checkpoints cannot be mixed.
        pretrained: local ImageNet weights for the backbone (see
            :func:`~graspsr_lib.grasp.backbones.load_imagenet_weights`), never downloaded; ``None``: random.
        expected_sha256: passed on to the weights check.
    """
    if backbone not in BACKBONES:
        raise ValueError(f"backbone: expected one of {BACKBONES}, got {backbone!r}")
    size = (input_size, input_size) if isinstance(input_size, (int, np.integer)) else tuple(input_size)
    if len(size) != 2 or not all(isinstance(v, (int, np.integer)) for v in size):
        raise ValueError(f"input_size: expected S or (H, W) pixels, got {input_size!r}")
    grid_shape(int(size[0]), int(size[1]))
    if channels not in CHANNEL_LAYOUTS:
        raise ValueError(f"channels: expected one of {CHANNEL_LAYOUTS}, got {channels!r}")
    if offset and anchors is None:
        anchors = THESIS_ANCHORS
    checked = check_anchors(offset, anchors)
    if not isinstance(n_angle_classes, (int, np.integer)) or n_angle_classes < 1:
        raise ValueError(f"n_angle_classes: expected a positive integer, got {n_angle_classes!r}")
    config = DetectorConfig(
        backbone=backbone,
        input_size=(int(size[0]), int(size[1])),
        channels=channels,
        width_mult=check_width(width_mult),
        offset=bool(offset),
        anchors=None if checked is None else tuple((float(a), float(b)) for a, b in checked),
        n_angle_classes=int(n_angle_classes),
    )
    model = GraspDetector(config)
    if pretrained is not None:
        model.pretrained = load_imagenet_weights(
            model.features, Path(pretrained), width_mult=config.width_mult, expected_sha256=expected_sha256
        )
    return model


def weight_size_mb(model: nn.Module) -> float:
    """Size of the weights in MiB (2**20 bytes): every parameter and buffer element at 4 bytes (fp32,
    whatever the current dtype) plus integer buffers (batch-norm counters) at their own size.

    This is the in-memory / checkpoint size of the fp32 model, not activation memory.
    """
    total = 0
    for tensor in [*model.parameters(), *model.buffers()]:
        total += tensor.numel() * (4 if tensor.is_floating_point() else tensor.element_size())
    return total / 2**20


class Checkpoint(NamedTuple):
    """A loaded detector and the ``extra`` dict saved with it (trainer state: epoch, optimizer...)."""

    model: GraspDetector
    extra: dict[str, Any]


def save_checkpoint(model: GraspDetector, path: Path, *, extra: dict[str, Any] | None = None) -> None:
    """Write the detector (config, weights, pretrained provenance) and ``extra`` to ``path`` atomically,
    as a :data:`CHECKPOINT_KIND` checkpoint (:func:`graspsr_lib.common.checkpoints.save_checkpoint`).

    ``extra`` must hold only what ``torch.load(weights_only=True)`` accepts: tensors, numbers, strings,
    and lists / tuples / dicts of them (store numpy RNG states as JSON strings); ``TypeError`` otherwise.
    """
    save_plain_checkpoint(Path(path), CHECKPOINT_KIND, {
        "config": model.config.as_dict(),
        "pretrained": model.pretrained,
        "state_dict": model.state_dict(),
        "extra": extra or {},
    })


def _read_checkpoint(path: Path, map_location: str | torch.device) -> dict[str, Any]:
    """The payload of a detector file, read with ``weights_only=True``; :class:`CheckpointError` (a
    ``ValueError``) naming ``path`` for anything else. Files of the :data:`LEGACY_FORMAT` are accepted."""
    path = Path(path)
    expected = f"a graspsr {CHECKPOINT_KIND!r} checkpoint (grasp-detector weights written by save_checkpoint)"
    payload = safe_load(path, expected, map_location=str(map_location))
    if not isinstance(payload, dict):
        raise CheckpointError(f"{path}: holds a {type(payload).__name__}, not a grasp-detector checkpoint; "
                              f"expected {expected}")
    if (payload.get("format"), payload.get("version")) == LEGACY_FORMAT:
        return payload
    if payload.get("format") != CHECKPOINT_FORMAT or "kind" not in payload:
        raise CheckpointError(f"{path}: not a grasp-detector checkpoint (no graspsr 'format' and 'kind'); "
                              f"expected {expected}")
    if payload["kind"] != CHECKPOINT_KIND:
        raise CheckpointError(f"{path}: a {payload['kind']!r} checkpoint, not grasp-detector weights; "
                              f"expected {expected}")
    missing = [name for name in ("config", "pretrained", "state_dict", "extra") if name not in payload]
    if missing:
        raise CheckpointError(f"{path}: grasp-detector checkpoint without {missing}; expected {expected}")
    return payload


def _check_same(path: Path, found: DetectorConfig, expected: DetectorConfig) -> None:
    differences = [
        f"{name} {getattr(found, name)!r} (expected {getattr(expected, name)!r})"
        for name in DetectorConfig.__dataclass_fields__
        if getattr(found, name) != getattr(expected, name)
    ]
    if differences:
        raise ValueError(
            f"{path}: checkpoint holds a {found.describe()}; expected a {expected.describe()}. "
            f"Differs in: {'; '.join(differences)}"
        )


def load_checkpoint(
    path: Path, *, expected: DetectorConfig | None = None, map_location: str | torch.device = "cpu"
) -> Checkpoint:
    """Rebuild the detector saved at ``path``; with ``expected``, refuse one of another configuration."""
    payload = _read_checkpoint(path, map_location)
    config = DetectorConfig.from_dict(payload["config"])
    if expected is not None:
        _check_same(Path(path), config, expected)
    model = GraspDetector(config)
    model.load_state_dict(payload["state_dict"])
    model.pretrained = payload["pretrained"]
    return Checkpoint(model=model, extra=payload["extra"])


def load_weights(model: GraspDetector, path: Path) -> dict[str, Any]:
    """Load the checkpoint at ``path`` into ``model`` (same configuration required); returns its ``extra``."""
    payload = _read_checkpoint(path, next(model.parameters()).device)
    _check_same(Path(path), DetectorConfig.from_dict(payload["config"]), model.config)
    model.load_state_dict(payload["state_dict"])
    model.pretrained = payload["pretrained"]
    return payload["extra"]
