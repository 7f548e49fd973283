"""Grasps from a trained detector: top-1 per image, multigrasp with rotated-rectangle NMS, latency.

Top-1 (the Cornell protocol) takes the slot of highest grasp probability ``z``. Multigrasp (thesis
Fig. 2.1, "select more than one result") keeps the ``k`` most probable grasps after greedy
non-maximum suppression: a candidate is suppressed when it is the same grasp as a kept one by the
rectangle metric's own rule (Jaccard index above ``jaccard_threshold`` and angles within
``angle_threshold_deg``; ``angle_threshold_deg=None`` suppresses by the Jaccard index alone).

Coordinates are input pixels of the detector (the crop), or image pixels when the crop's
:class:`~graspsr_lib.grasp.crop.CropWindow` is given (``window.to_image``, which also undoes the 224
resize).
"""
from __future__ import annotations

import copy
import statistics
import time
from contextlib import nullcontext
from typing import Any, NamedTuple

import numpy as np
import torch
import torch.nn as nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from graspsr_lib.grasp.crop import CropWindow, crop_sample
from graspsr_lib.grasp.detector import GraspDetector
from graspsr_lib.grasp.encoding import Decoded
from graspsr_lib.grasp.rectangles import angle_difference, corners_to_grasp, grasp_to_corners, jaccard
from graspsr_lib.grasp.training import network_input


def predict(model: GraspDetector, images: torch.Tensor) -> Decoded:
    """Decoded predictions of ``model`` (switched to eval mode) for images ``(N, 3, H, W)`` in [0, 1]."""
    model.eval()
    with torch.no_grad():
        return model.decode(model(images))


def _to_output(corners: np.ndarray, window: CropWindow | None) -> np.ndarray:
    return corners if window is None else window.to_image(corners)


def top1_corners(decoded: Decoded, *, window: CropWindow | None = None) -> np.ndarray:
    """Corners ``(N, 4, 2)`` of the most probable grasp of each image (input pixels, or image pixels
    through ``window``)."""
    best = decoded.probability.argmax(dim=1)
    grasps = decoded.grasps[torch.arange(len(best)), best].detach().cpu().numpy().astype(np.float64)
    return _to_output(grasp_to_corners(grasps), window)


class Detections(NamedTuple):
    """The grasps kept for one image, most probable first.

    corners ``(K, 4, 2)`` and grasps ``(K, 5)`` ``[x, y, theta, w, h]`` in the output frame (input pixels,
    or image pixels through the window), probability ``(K,)``.
    """

    corners: np.ndarray
    grasps: np.ndarray
    probability: np.ndarray


def non_maximum_suppression(
    grasps: np.ndarray,
    probability: np.ndarray,
    *,
    k: int,
    jaccard_threshold: float = 0.25,
    angle_threshold_deg: float | None = 30.0,
) -> np.ndarray:
    """Indices (most probable first, at most ``k``) kept by greedy NMS over rotated rectangles.

    Args:
        grasps: ``(M, 5)`` ``[x, y, theta, w, h]``; probability: ``(M,)``.
        jaccard_threshold, angle_threshold_deg: a candidate is dropped when, for a kept grasp, the
            Jaccard index exceeds ``jaccard_threshold`` and (unless ``None``) the angle difference
            modulo pi is below ``angle_threshold_deg``.
    """
    if k < 1:
        raise ValueError(f"k: expected at least 1 grasp per image, got {k}")
    if not 0.0 <= jaccard_threshold <= 1.0:
        raise ValueError(f"jaccard_threshold: expected a Jaccard index in [0, 1], got {jaccard_threshold}")
    grasps = np.asarray(grasps, dtype=np.float64)
    order = np.argsort(-np.asarray(probability), kind="stable")
    corners = grasp_to_corners(grasps)
    kept: list[int] = []
    while len(order) and len(kept) < k:
        best, rest = order[0], order[1:]
        kept.append(int(best))
        same = jaccard(np.broadcast_to(corners[best], corners[rest].shape), corners[rest]) > jaccard_threshold
        if angle_threshold_deg is not None:
            same &= angle_difference(grasps[rest, 2], grasps[best, 2]) < np.deg2rad(angle_threshold_deg)
        order = rest[~same]
    return np.array(kept, dtype=np.int64)


def multigrasp(
    decoded: Decoded,
    *,
    k: int = 5,
    jaccard_threshold: float = 0.25,
    angle_threshold_deg: float | None = 30.0,
    min_probability: float = 0.0,
    window: CropWindow | None = None,
) -> list[Detections]:
    """Top-``k`` grasps per image after :func:`non_maximum_suppression`, those with ``z > min_probability``."""
    results = []
    for grasps_t, probability_t in zip(decoded.grasps, decoded.probability):
        grasps = grasps_t.detach().cpu().numpy().astype(np.float64)
        probability = probability_t.detach().cpu().numpy().astype(np.float64)
        kept = np.flatnonzero(probability > min_probability)
        if len(kept):
            kept = kept[
                non_maximum_suppression(
                    grasps[kept], probability[kept], k=k,
                    jaccard_threshold=jaccard_threshold, angle_threshold_deg=angle_threshold_deg,
                )
            ]
        corners = _to_output(grasp_to_corners(grasps[kept]), window)
        results.append(Detections(corners=corners, grasps=corners_to_grasp(corners), probability=probability[kept]))
    return results


def _fold_pairs(module: nn.Module) -> list[tuple[nn.Module, str, str]]:
    """``(parent, conv name, bn name)`` of every convolution directly followed by a batch norm.

    Two patterns cover the three backbones: a ``Conv2d`` followed by a ``BatchNorm2d`` inside an
    ``nn.Sequential`` (Darknet's conv blocks, ResNet's downsample and the passthrough), and torchvision's
    naming where ``forward`` applies ``bn{k}`` right after ``conv{k}`` (ResNet's stem and bottlenecks).
    """
    pairs = []
    for parent in module.modules():
        children = dict(parent.named_children())
        if isinstance(parent, nn.Sequential):
            names = list(children)
            pairs += [
                (parent, a, b) for a, b in zip(names, names[1:])
                if isinstance(children[a], nn.Conv2d) and isinstance(children[b], nn.BatchNorm2d)
            ]
        else:
            pairs += [
                (parent, name, "bn" + name[4:]) for name, child in children.items()
                if name.startswith("conv") and isinstance(child, nn.Conv2d)
                and isinstance(children.get("bn" + name[4:]), nn.BatchNorm2d)
            ]
    return pairs


def inference_copy(model: GraspDetector, *, bf16: bool = False, channels_last: bool = False) -> GraspDetector:
    """A copy of ``model`` for fast inference: batch norm folded into the convolutions, eval mode,
    optionally bfloat16 weights (``bf16``, not autocast) and channels-last memory format.

    Eager batch-1 CPU inference spends much of its time on batch norm and, under autocast, on re-casting
    every weight on every call; the copy does both once. Its outputs equal ``model``'s in fp32 (to
    rounding). The copy's parameter names differ (folded batch norms become ``nn.Identity``): do not save
    it as a checkpoint.
    """
    copied = copy.deepcopy(model).eval()
    for parent, conv_name, bn_name in _fold_pairs(copied):
        setattr(parent, conv_name, fuse_conv_bn_eval(getattr(parent, conv_name), getattr(parent, bn_name)))
        setattr(parent, bn_name, nn.Identity())
    if bf16:
        copied = copied.to(torch.bfloat16)
    return copied.to(memory_format=torch.channels_last if channels_last else torch.contiguous_format)


def latency_ms(
    model: GraspDetector,
    input_size: tuple[int, int] = (360, 360),
    *,
    repeats: int = 20,
    warmup: int = 3,
    channels_last: bool = False,
    bf16: bool = False,
    folded: bool = False,
) -> dict[str, Any]:
    """Warm latency per image (batch 1) of forward pass, decoding and top-1 selection.

    ``channels_last`` converts model and input to that memory format; ``bf16`` runs under
    ``torch.autocast`` with bfloat16 on the model's device, or, with ``folded``, in bfloat16 weights;
    ``folded`` times :func:`inference_copy` instead of ``model``. The eager model is left in eval mode
    (and in channels-last format when asked). Returns ``{"median_ms", "min_ms", "cpu_ms_median", ...}``:
    wall time per image, and process CPU time per image (all threads; less sensitive to other load).
    """
    if repeats < 1 or warmup < 0:
        raise ValueError(f"repeats >= 1 and warmup >= 0 expected, got repeats={repeats}, warmup={warmup}")
    device = next(model.parameters()).device
    memory_format = torch.channels_last if channels_last else torch.contiguous_format
    x = torch.rand(1, 3, *input_size, device=device).contiguous(memory_format=memory_format)
    if folded:
        forward = inference_copy(model, bf16=bf16, channels_last=channels_last)
        autocast: Any = nullcontext()
    else:
        forward = model.eval().to(memory_format=memory_format)
        autocast = torch.autocast(device.type, dtype=torch.bfloat16) if bf16 else nullcontext()

    def once() -> None:
        with torch.no_grad(), autocast:
            decoded = model.decode(forward(x))
            int(decoded.probability.argmax())

    for _ in range(warmup):
        once()
    times, cpu_times = [], []
    for _ in range(repeats):
        start, cpu_start = time.perf_counter(), time.process_time()
        once()
        times.append(1000.0 * (time.perf_counter() - start))
        cpu_times.append(1000.0 * (time.process_time() - cpu_start))
    return {
        "median_ms": statistics.median(times),
        "min_ms": min(times),
        "cpu_ms_median": statistics.median(cpu_times),
        "repeats": repeats,
        "warmup": warmup,
        "input_size": list(input_size),
        "channels_last": channels_last,
        "bf16": bf16,
        "folded": folded,
        "device": str(device),
        "torch_threads": torch.get_num_threads(),
    }


def detect_in_window(model: Any, rgb: np.ndarray, depth: np.ndarray, window: CropWindow, *,
                     k: int = 5) -> Detections:
    """The ``k`` most probable grasps (after NMS) of ``model`` on the ``window`` of an image ``(H, W, 3)`` with
    its depth ``(H, W)``, in the image's pixels (eval mode, no gradient, on the model's device).

    ``model``: a :class:`GraspDetector`, or any object with its ``config``, ``decode(raw)`` and a call
    ``raw = model(x)`` (e.g. :class:`graspsr_lib.grasp.export.OnnxDetector`, run by ONNX Runtime or OpenVINO)."""
    sample = crop_sample(rgb, depth, np.zeros((0, 4, 2)), np.zeros((0, 4, 2)), window)
    device = next(model.parameters()).device if isinstance(model, nn.Module) else torch.device("cpu")
    x = torch.from_numpy(network_input(sample, model.config.channels))[None].to(device)
    if isinstance(model, nn.Module):
        model.eval()
    with torch.no_grad():
        decoded = model.decode(model(x))
    return multigrasp(decoded, k=k, window=window)[0]


class CropDetector:
    """A trained detector as a grasp method on a square crop (the robot trials' 360x360 workspace crop).

    The crop is resized to the detector's input size (224 for "Ours 224", as in the thesis) with area
    interpolation; detections come back in the crop's pixels, most probable first (top-``k`` after NMS).
    ``backend``: the runtime (``"torch"``, ``"onnxruntime"``, ``"openvino"``; see
    :mod:`graspsr_lib.common.onnx_runtime`); another than torch runs the exported graph of ``model``
    (``onnx_path``, exported now when ``None``). The trials stay on torch unless
    :func:`graspsr_lib.grasp.export.trial_backend` found the identical top-k on every trial image.
    """

    def __init__(self, model: GraspDetector, name: str, *, k: int = 5, backend: str = "torch",
                 onnx_path: Any = None) -> None:
        from graspsr_lib.grasp.export import backend_detector

        self.model = model.eval()
        self.name = name
        self.k = k
        self.backend = backend
        self.runner = backend_detector(self.model, backend, onnx_path)

    def detect(self, rgb: np.ndarray, depth: np.ndarray, k: int | None = None) -> Detections:
        """``rgb`` uint8 ``(S, S, 3)`` and ``depth`` float32 ``(S, S)`` metres of a square crop."""
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] != rgb.shape[1]:
            raise ValueError(f"rgb of shape {rgb.shape}; expected a square crop (S, S, 3)")
        if depth.shape != rgb.shape[:2]:
            raise ValueError(f"depth of shape {depth.shape}; expected {rgb.shape[:2]}, the crop's (S, S)")
        window = CropWindow(0, 0, size=rgb.shape[0], output_size=self.model.config.input_size[0])
        return detect_in_window(self.runner, rgb, depth, window, k=self.k if k is None else k)
