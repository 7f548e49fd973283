"""ONNX export of a grasp detector, the detector run by ONNX Runtime / OpenVINO, and the checks that keep
the robot trials on torch unless another runtime agrees on every image.

The exported graph is the BN-folded copy (:func:`~graspsr_lib.grasp.inference.inference_copy`) of the
network, normalisation included: input ``image`` float32 ``(N, 3, H, W)`` in [0, 1] (RGB / 255, or the
RG-D image of :func:`~graspsr_lib.grasp.crop.rgd_input`), output ``raw`` float32 ``(N, A, 5 + C, S, S)``,
exactly ``GraspDetector.forward``'s. ``N`` is dynamic; ``H = W`` is fixed at the detector's input size
(Darknet-19's passthrough pads odd stride-16 maps, a shape-dependent step a traced graph keeps for one
size only), recorded in the sidecar.

Decoding is a post-processing step outside the graph, and it is the library's own:
:meth:`OnnxDetector.decode` is :func:`graspsr_lib.grasp.encoding.decode` with the sidecar's stride,
offset and anchors, applied to the graph's output (numpy wrapped as a tensor, no copy), followed by the
same top-1 / NMS selection as torch (:mod:`graspsr_lib.grasp.inference`).

The sidecar ``<name>.json`` beside ``<name>.onnx`` records the input size, channels, normalisation,
anchors, angle classes, stride, output layout, the exporting package versions and the checkpoint's
provenance (its path, sha256, and the cache key record of the run that trained it where present).
"""
from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.common.cpu import cpu_capabilities
from graspsr_lib.common.onnx_runtime import BACKENDS, OnnxSession, check_backend
from graspsr_lib.common.provenance import package_versions, sha256_file
from graspsr_lib.grasp.backbones import input_normalisation
from graspsr_lib.grasp.detector import DetectorConfig, GraspDetector
from graspsr_lib.grasp.encoding import STRIDE_PX, Decoded, decode
from graspsr_lib.grasp.inference import CropDetector, Detections, inference_copy

SIDECAR_FORMAT = ("graspsr-onnx-detector", 1)
OPSET = 17
INPUT_NAME, OUTPUT_NAME = "image", "raw"
EXPORT_PACKAGES: tuple[str, ...] = ("torch", "onnx", "onnxruntime", "openvino", "onnxscript")


class ExportableDetector(nn.Module):
    """The graph exported: normalisation, features and the 1 x 1 detection layer of a (folded) detector,
    without the input checks of ``GraspDetector.forward`` (data-dependent Python, not graph operations).
    ``(N, 3, H, W)`` in [0, 1] -> ``(N, A, 5 + C, S, S)``."""

    def __init__(self, detector: GraspDetector) -> None:
        super().__init__()
        self.detector = detector

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        d = self.detector
        out = d.detection(d.features((x - d.input_mean) / d.input_std))
        n, _, s_h, s_w = out.shape
        return out.reshape(n, d.num_anchors, d.channels_per_anchor, s_h, s_w)


@dataclass(frozen=True)
class ExportedDetector:
    """The files of one export: the graph and its sidecar JSON."""

    onnx: Path
    sidecar: Path


def checkpoint_provenance(checkpoint: Path | None, extra: dict[str, Any] | None) -> dict[str, Any]:
    """Where the weights came from: the checkpoint path (repository-relative when inside it), its sha256,
    and the cache key record (``extra["cache_key"]``) of the run that trained it, ``None`` when absent."""
    if checkpoint is None:
        return {"checkpoint": None, "sha256": None, "cache_key": None}
    record = (extra or {}).get("cache_key")
    return {"checkpoint": paths.display_path(Path(checkpoint)), "sha256": sha256_file(Path(checkpoint)),
            "cache_key": record if isinstance(record, dict) else None}


def detector_sidecar(config: DetectorConfig, provenance: dict[str, Any]) -> dict[str, Any]:
    """The sidecar record of an exported detector of ``config`` (see the module docstring)."""
    mean, std = input_normalisation(config.backbone)
    return {
        "format": SIDECAR_FORMAT[0], "version": SIDECAR_FORMAT[1],
        "config": config.as_dict(),
        "input": {"name": INPUT_NAME, "shape": ["N", 3, *config.input_size], "dtype": "float32",
                  "channels": config.channels,
                  "values": "[0, 1]: RGB / 255" if config.channels == "rgb"
                  else "[0, 1]: R / 255, G / 255, normalised depth (crop.rgd_input)",
                  "normalisation_in_graph": {"mean": list(mean), "std": list(std)}},
        "output": {"name": OUTPUT_NAME, "layout": "(N, A, 5 + C, S, S): t_x, t_y, t_w, t_h, t_z, C angle logits",
                   "anchors": None if config.anchors is None else [list(a) for a in config.anchors],
                   "n_angle_classes": config.n_angle_classes, "stride_px": STRIDE_PX, "offset": config.offset},
        "post_processing": "graspsr_lib.grasp.encoding.decode(raw, stride, offset, anchors), then top-1 or "
                           "inference.multigrasp (rotated-rectangle NMS), as for the torch model",
        "batch_norm": "folded into the convolutions (inference.inference_copy)",
        "opset": OPSET,
        "packages": package_versions(EXPORT_PACKAGES),
        "provenance": provenance,
    }


def export_detector(model: GraspDetector, path: Path, *, checkpoint: Path | None = None,
                    extra: dict[str, Any] | None = None) -> ExportedDetector:
    """Write ``model`` (BN folded, fp32) to the ONNX file ``path`` and its sidecar ``path.with_suffix('.json')``.

    ``checkpoint`` / ``extra``: the file the weights were read from and its ``extra`` (for the provenance:
    :func:`checkpoint_provenance`). Both files are written atomically. Returns their paths.
    """
    path = Path(path)
    if path.suffix != ".onnx":
        raise ValueError(f"{path}: expected an output file name ending in .onnx")
    folded = inference_copy(model.float())
    example = torch.rand(1, 3, *model.config.input_size)
    staged = path.with_name(f".{path.name}.partial")
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer warnings about the passthrough's shape-dependent pad
        torch.onnx.export(ExportableDetector(folded).eval(), (example,), str(staged), dynamo=False,
                          input_names=[INPUT_NAME], output_names=[OUTPUT_NAME], opset_version=OPSET,
                          dynamic_axes={INPUT_NAME: {0: "N"}, OUTPUT_NAME: {0: "N"}})
    staged.replace(path)
    sidecar = path.with_suffix(".json")
    atomic_write_text(sidecar, json.dumps(detector_sidecar(model.config, checkpoint_provenance(checkpoint, extra)),
                                          indent=1))
    return ExportedDetector(path, sidecar)


def read_sidecar(path: Path) -> dict[str, Any]:
    """The sidecar JSON of an exported detector (``path``: the ``.onnx`` or the ``.json``); ``ValueError``
    naming the file when it is not one."""
    sidecar = Path(path).with_suffix(".json")
    try:
        record = json.loads(sidecar.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"{sidecar}: no readable detector sidecar JSON ({error}); expected the file written by "
                         "`graspsr export detector` beside the .onnx") from None
    if (record.get("format"), record.get("version")) != SIDECAR_FORMAT:
        raise ValueError(f"{sidecar}: not a graspsr ONNX detector sidecar (format {record.get('format')!r}); "
                         f"expected {SIDECAR_FORMAT}")
    return record


class OnnxDetector:
    """An exported detector run by ONNX Runtime or OpenVINO, usable wherever the torch detector is
    called for grasps (:func:`~graspsr_lib.grasp.inference.detect_in_window`, :class:`CropDetector`).

    ``self(x)``: raw output tensor ``(N, A, 5 + C, S, S)`` for a float tensor ``(N, 3, H, W)`` (``H, W`` the
    exported input size; ``ValueError`` naming it otherwise); :meth:`decode`: the library's decoding.
    """

    stride: int = STRIDE_PX

    def __init__(self, onnx_path: Path, backend: str, *, threads: int | None = None) -> None:
        self.onnx_path = Path(onnx_path)
        self.sidecar = read_sidecar(self.onnx_path)
        self.config = DetectorConfig.from_dict(self.sidecar["config"])
        self.backend = backend
        self.session = OnnxSession(self.onnx_path, backend, threads=threads)

    @property
    def anchors(self) -> np.ndarray | None:
        return None if self.config.anchors is None else np.array(self.config.anchors, dtype=np.float64)

    def raw(self, x: np.ndarray) -> np.ndarray:
        """float32 ``(N, A, 5 + C, S, S)`` for float32 ``(N, 3, H, W)`` in [0, 1]."""
        if x.ndim != 4 or x.shape[1] != 3 or tuple(x.shape[2:]) != tuple(self.config.input_size):
            raise ValueError(f"{self.onnx_path.name}: input of shape {tuple(x.shape)}; the exported graph expects "
                             f"(N, 3, {self.config.input_size[0]}, {self.config.input_size[1]})")
        return self.session.run(x)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(self.raw(x.detach().cpu().numpy()))

    def decode(self, raw: torch.Tensor) -> Decoded:
        """:func:`graspsr_lib.grasp.encoding.decode` with this detector's stride, offset and anchors."""
        return decode(raw, stride=self.stride, offset=self.config.offset, anchors=self.anchors)


def export_cache_path(checkpoint: Path) -> Path:
    """Where ``graspsr detect --backend`` keeps the export of ``checkpoint``:
    ``<cache>/onnx_exports/<first 16 hex of sha256(checkpoint sha256, export package versions)>/detector.onnx``
    (not a model-cache entry: it is derived from the file, and rewritten when either changes)."""
    import hashlib

    digest = hashlib.sha256(json.dumps([sha256_file(Path(checkpoint)), package_versions(EXPORT_PACKAGES),
                                        SIDECAR_FORMAT]).encode()).hexdigest()[:16]
    return paths.cache_dir() / "onnx_exports" / digest / "detector.onnx"


def exported_for(model: GraspDetector, checkpoint: Path, extra: dict[str, Any] | None = None) -> Path:
    """The ONNX file of ``checkpoint`` in :func:`export_cache_path`, exported now when it is not there."""
    target = export_cache_path(checkpoint)
    if not (target.is_file() and target.with_suffix(".json").is_file()):
        export_detector(model, target, checkpoint=checkpoint, extra=extra)
    return target


def backend_detector(model: GraspDetector, backend: str, onnx_path: Path | None = None, *,
                     threads: int | None = None) -> GraspDetector | OnnxDetector:
    """``model`` itself for ``backend="torch"``; otherwise an :class:`OnnxDetector` of ``onnx_path`` (exported
    now into a temporary folder when ``None``)."""
    check_backend(backend, allow_auto=False)
    if backend == "torch":
        return model
    if onnx_path is None:
        import tempfile

        onnx_path = export_detector(model, Path(tempfile.mkdtemp(prefix="graspsr_onnx_")) / "detector.onnx").onnx
    return OnnxDetector(onnx_path, backend, threads=threads)


@dataclass(frozen=True)
class TopkCheck:
    """Whether another runtime gives the same top-k as torch on every image of a set.

    ``identical``: all images agree; ``mismatches``: ``(image index, what differs)``; ``max_corner_px``: the
    largest corner difference, pixels, among agreeing images."""

    backend: str
    n_images: int
    identical: bool
    mismatches: tuple[tuple[int, str], ...]
    max_corner_px: float


def same_topk(reference: Detections, other: Detections, *, corner_tol_px: float = 0.05) -> str | None:
    """``None`` when ``other`` holds the same grasps as ``reference`` in the same order (corners within
    ``corner_tol_px`` pixels); otherwise what differs."""
    if len(reference.corners) != len(other.corners):
        return f"{len(other.corners)} grasps instead of {len(reference.corners)}"
    if len(reference.corners) == 0:
        return None
    worst = float(np.abs(reference.corners - other.corners).max())
    if worst > corner_tol_px:
        return f"corners differ by up to {worst:.3f} px (tolerance {corner_tol_px})"
    return None


def trial_topk_check(model: GraspDetector, crops: list[tuple[np.ndarray, np.ndarray]], backend: str, *,
                     k: int = 5, onnx_path: Path | None = None, corner_tol_px: float = 0.05) -> TopkCheck:
    """Run the robot-trial adapter (:class:`CropDetector`) with torch and with ``backend`` on every crop
    ``(rgb uint8 (S, S, 3), depth float32 (S, S))`` and compare the top-``k`` (:func:`same_topk`)."""
    reference = CropDetector(model, "torch", k=k)
    other = CropDetector(model, backend, k=k, backend=backend, onnx_path=onnx_path)
    mismatches, worst = [], 0.0
    for index, (rgb, depth) in enumerate(crops):
        a, b = reference.detect(rgb, depth), other.detect(rgb, depth)
        problem = same_topk(a, b, corner_tol_px=corner_tol_px)
        if problem is not None:
            mismatches.append((index, problem))
        elif len(a.corners):
            worst = max(worst, float(np.abs(a.corners - b.corners).max()))
    return TopkCheck(backend, len(crops), not mismatches, tuple(mismatches), worst)


def trial_backend(model: GraspDetector, crops: list[tuple[np.ndarray, np.ndarray]], requested: str, *,
                  k: int = 5) -> tuple[str, str]:
    """The runtime the robot trials may use: ``requested`` when :func:`trial_topk_check` finds the identical
    top-``k`` on every trial crop, else ``"torch"``; returns ``(backend, reason)``."""
    check_backend(requested, allow_auto=False)
    if requested == "torch":
        return "torch", "torch requested"
    check = trial_topk_check(model, crops, requested, k=k)
    if check.identical:
        return requested, f"{requested}: identical top-{k} to torch on all {check.n_images} trial images"
    return "torch", (f"{requested} differs from torch on {len(check.mismatches)} of {check.n_images} trial images "
                     f"(first: image {check.mismatches[0][0]}, {check.mismatches[0][1]}); the trials stay on torch")


# ---------------------------------------------------------------------------------------------- int8


class Int8Unsupported(ValueError):
    """int8 asked on a CPU without VNNI (it would be slower than fp32) and not forced."""


def int8_refusal(*, allow_slow: bool, caps: Any = None) -> str | None:
    """Why int8 is refused here (``None`` when it is offered): this CPU lacks VNNI (``avx512_vnni`` /
    ``avx_vnni`` / AMX-INT8), so int8 kernels are emulated and slower than fp32; ``allow_slow`` (e.g. to
    measure int8 accuracy) lifts the refusal."""
    caps = cpu_capabilities(ask_torch=False) if caps is None else caps
    if caps.avx512_vnni or caps.avx_vnni or caps.amx_int8 or allow_slow:
        return None
    return (f"int8 is offered only on a CPU with VNNI (avx512_vnni, avx_vnni or amx_int8); this one "
            f"({caps.model_name or 'unknown model'}) has none, so int8 would run slower than fp32. Pass "
            "--allow-slow-int8 to quantise anyway (to measure its accuracy)")


def quantize_detector_int8(onnx_path: Path, calibration: list[np.ndarray], out_path: Path, *,
                           allow_slow: bool = False, caps: Any = None) -> Path:
    """Post-training static int8 quantisation (ONNX Runtime ``quantize_static``, QDQ, per-channel weights,
    MinMax calibration) of the exported detector at ``onnx_path`` into ``out_path`` (sidecar copied, marked
    int8).

    ``calibration``: float32 ``(3, H, W)`` network inputs of *training* images only (the caller's duty:
    the held-out images measure the accuracy). Raises :class:`Int8Unsupported` on a CPU without VNNI
    unless ``allow_slow``.
    """
    refusal = int8_refusal(allow_slow=allow_slow, caps=caps)
    if refusal is not None:
        raise Int8Unsupported(refusal)
    if not calibration:
        raise ValueError("calibration: expected at least one training image (float32 (3, H, W))")
    from onnxruntime.quantization import (CalibrationDataReader, QuantFormat, QuantType, quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.items = iter([{INPUT_NAME: np.asarray(x, np.float32)[None]} for x in calibration])

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self.items, None)

    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    prepared = out_path.with_name(f".{out_path.stem}.pre.onnx")
    try:
        quant_pre_process(str(onnx_path), str(prepared))
        symbolic = True
    except Exception:  # ONNX Runtime raises a bare Exception("Incomplete symbolic shape inference") on the
        # Darknet-19 detector graphs (their dynamic batch); ONNX's own shape inference is enough for a CNN
        quant_pre_process(str(onnx_path), str(prepared), skip_symbolic_shape=True)
        symbolic = False
    quantize_static(str(prepared), str(out_path), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
    prepared.unlink(missing_ok=True)
    sidecar = read_sidecar(Path(onnx_path))
    sidecar["precision"] = {"int8": "ONNX Runtime quantize_static, QDQ, per-channel int8 weights, uint8 "
                                    "activations, MinMax calibration", "calibration_images": len(calibration),
                            "symbolic_shape_inference": symbolic,
                            "allow_slow": allow_slow}
    atomic_write_text(out_path.with_suffix(".json"), json.dumps(sidecar, indent=1))
    return out_path


__all__ = ["BACKENDS", "ExportableDetector", "ExportedDetector", "OnnxDetector", "TopkCheck", "Int8Unsupported",
           "backend_detector", "checkpoint_provenance", "detector_sidecar", "export_detector", "exported_for",
           "int8_refusal", "quantize_detector_int8", "read_sidecar", "same_topk", "trial_backend",
           "trial_topk_check"]


# ---------------------------------------------------------------------------------------------- CLI


def detect_runner(model: GraspDetector, checkpoint: Path, extra: dict[str, Any] | None, requested: str,
                  window_size: int, *, threads: int | None = None) -> tuple[Any, Any]:
    """What ``graspsr detect --backend requested`` runs: ``(runner, choice)``, the runner being ``model``
    (torch) or an :class:`OnnxDetector` of the checkpoint's export (:func:`exported_for`), and ``choice`` a
    :class:`~graspsr_lib.common.onnx_runtime.BackendChoice`. ``auto`` times torch and the available ONNX
    runtimes once per machine, checkpoint and input size (:func:`~graspsr_lib.common.onnx_runtime.choose_backend`).
    The exported graph has the detector's input size: a window resized to another ``window_size`` (an image
    under 360 pixels a side) runs on torch (``auto``), or is refused naming the sizes (a runtime asked)."""
    from graspsr_lib.common.onnx_runtime import BackendChoice, choose_backend

    check_backend(requested)
    model.eval()
    if requested == "torch":
        return model, BackendChoice("torch", requested, "torch as requested")
    exported_size = model.config.input_size[0]
    if window_size != exported_size:
        if requested == "auto":
            return model, BackendChoice("torch", requested, f"the image's window is resized to {window_size} px, the "
                                        f"exported graph takes {exported_size}: torch")
        raise ValueError(f"--backend {requested}: the image's window is resized to {window_size} px but the exported "
                         f"graph takes {exported_size}x{exported_size} (images of at least 360 px a side); use "
                         "--backend torch")
    example = torch.rand(1, 3, *model.config.input_size)
    onnx_path: list[Path] = []

    def onnx_path_now() -> Path:
        if not onnx_path:
            onnx_path.append(exported_for(model, checkpoint, extra))
        return onnx_path[0]

    if requested != "auto":
        choice = choose_backend(requested, model_key="", timers={})
        return OnnxDetector(onnx_path_now(), requested, threads=threads), choice

    def torch_timer() -> Any:
        def call() -> None:
            with torch.no_grad():
                model(example)
        return call

    def onnx_timer(backend: str) -> Any:
        def make() -> Any:
            runner = OnnxDetector(onnx_path_now(), backend, threads=threads)
            array = example.numpy()
            return lambda: runner.raw(array)
        return make

    choice = choose_backend("auto", model_key=f"detector:{sha256_file(Path(checkpoint))}:{exported_size}",
                            timers={"torch": torch_timer, "onnxruntime": onnx_timer("onnxruntime"),
                                    "openvino": onnx_timer("openvino")}, threads=threads)
    if choice.backend == "torch":
        return model, choice
    return OnnxDetector(onnx_path_now(), choice.backend, threads=threads), choice


def calibration_inputs(folder: Path, config: DetectorConfig, *, limit: int = 64) -> list[np.ndarray]:
    """Network inputs float32 ``(3, S, S)`` of up to ``limit`` RGB images of ``folder`` (sorted, ``*r.png``
    Cornell names or any PNG/JPEG), each its centred window as ``graspsr detect`` sees it. RGB detectors only."""
    from graspsr_lib.grasp.crop import crop_sample
    from graspsr_lib.grasp.detect import detection_window, read_rgb
    from graspsr_lib.grasp.training import network_input

    if config.channels != "rgb":
        raise ValueError(f"--calibration-dir: int8 calibration from image files supports RGB detectors; this one "
                         f"is {config.channels.upper()}")
    files = sorted(p for p in Path(folder).rglob("*") if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    if not files:
        raise FileNotFoundError(f"--calibration-dir {folder}: no PNG or JPEG training images there")
    inputs = []
    for file in files[:limit]:
        rgb = read_rgb(file)
        window = detection_window(rgb.shape[:2], config.input_size[0])
        if window.output_size != config.input_size[0]:
            continue
        sample = crop_sample(rgb, np.zeros(rgb.shape[:2], np.float32), np.zeros((0, 4, 2)), np.zeros((0, 4, 2)),
                             window)
        inputs.append(network_input(sample, config.channels))
    return inputs


def run_export_detector(args: Any) -> int:
    """``graspsr export detector``: ``<out-dir>/<checkpoint stem>.onnx`` and ``.json`` (and with ``--int8``
    ``<stem>_int8.onnx``); prints the paths. 2 with a one-line error for a user error."""
    import sys

    from graspsr_lib.grasp.detect import _checkpoint_path, load_committed_detector

    try:
        checkpoint = _checkpoint_path(args.checkpoint)
        if args.int8:
            refusal = int8_refusal(allow_slow=args.allow_slow_int8)
            if refusal is not None:
                raise Int8Unsupported(refusal)
            if args.calibration_dir is None:
                raise ValueError("--int8 needs --calibration-dir (a folder of training images)")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            committed = load_committed_detector(checkpoint)
        for message in committed.warnings:
            print(f"graspsr export: warning: {message}", file=sys.stderr)
        exported = export_detector(committed.model, Path(args.out_dir) / f"{checkpoint.stem}.onnx",
                                   checkpoint=checkpoint, extra=committed.extra)
        written = [exported.onnx, exported.sidecar]
        if args.int8:
            calibration = calibration_inputs(args.calibration_dir, committed.model.config)
            int8 = quantize_detector_int8(exported.onnx, calibration, exported.onnx.with_name(
                f"{checkpoint.stem}_int8.onnx"), allow_slow=args.allow_slow_int8)
            written += [int8, int8.with_suffix(".json")]
    except (FileNotFoundError, ValueError, OSError) as error:
        print(f"graspsr export: error: {error}", file=sys.stderr)
        return 2
    for path in written:
        print(path)
    return 0
