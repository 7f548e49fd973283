"""Configurable post-training static int8 quantisation of an exported detector (ONNX Runtime), with the
calibration images checked against the held-out ones.

:func:`graspsr_lib.grasp.export.quantize_detector_int8` quantises every node with MinMax ranges. Here a
:class:`QuantConfig` chooses the calibration method (``minmax`` / ``percentile`` / ``entropy``), the nodes
kept in float (``exclude``: node names, or :data:`HEAD` for the 1 x 1 detection convolution whose output is
the raw grasp / objectness / angle tensor), symmetric activations and ``reduce_range`` (7-bit weights, which
keeps the u8 x s8 products of CPUs without VNNI from saturating their 16-bit sums).

Calibration inputs are float32 ``(3, H, W)`` network inputs in [0, 1] of *training* images only:
:func:`check_calibration` refuses an empty set, a wrongly shaped or out-of-range input, and any input whose
content digest (:func:`input_digest`) is among the held-out images' digests.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.grasp.export import INPUT_NAME, OUTPUT_NAME, Int8Unsupported, int8_refusal, read_sidecar

HEAD = "head"
"""Symbolic name in :attr:`QuantConfig.exclude` for the detection convolution producing the output tensor."""
CALIBRATION_METHODS: tuple[str, ...] = ("minmax", "percentile", "entropy")


@dataclass(frozen=True)
class QuantConfig:
    """One post-training static quantisation recipe (QDQ, int8 weights).

    ``calibration``: one of :data:`CALIBRATION_METHODS`; ``percentile``: the percentile of ``|x|`` kept by
    ``percentile`` calibration (in (90, 100]); ``exclude``: node names kept float (``"head"``: the
    detection convolution); ``activation_symmetric``: symmetric int8 activations (else asymmetric uint8);
    ``reduce_range``: 7-bit weights; ``per_channel``: one weight scale per output channel.
    """

    name: str
    calibration: str = "minmax"
    percentile: float = 99.999
    exclude: tuple[str, ...] = ()
    activation_symmetric: bool = False
    reduce_range: bool = False
    per_channel: bool = True

    def __post_init__(self) -> None:
        if self.calibration not in CALIBRATION_METHODS:
            raise ValueError(f"QuantConfig.calibration = {self.calibration!r}; expected one of {CALIBRATION_METHODS}")
        if not 90.0 < float(self.percentile) <= 100.0:
            raise ValueError(f"QuantConfig.percentile = {self.percentile!r}; expected a value in (90, 100]")
        if isinstance(self.exclude, str) or not all(isinstance(n, str) and n for n in self.exclude):
            raise ValueError(f"QuantConfig.exclude = {self.exclude!r}; expected a tuple of node names (or 'head')")
        if not self.name:
            raise ValueError("QuantConfig.name: expected a non-empty name")

    def as_dict(self) -> dict[str, Any]:
        """Plain values for a record."""
        return {**asdict(self), "exclude": list(self.exclude)}

    def describe(self) -> str:
        """One line: method, float nodes, activation type, weight range."""
        method = f"percentile {self.percentile}" if self.calibration == "percentile" else self.calibration
        kept = ", ".join(self.exclude) if self.exclude else "none"
        act = "symmetric int8" if self.activation_symmetric else "asymmetric uint8"
        return (f"ONNX Runtime quantize_static, QDQ, {'per-channel' if self.per_channel else 'per-tensor'} int8 "
                f"weights{' (reduce_range: 7 bits)' if self.reduce_range else ''}, {act} activations, {method} "
                f"calibration; float nodes: {kept}")


def input_digest(x: np.ndarray) -> str:
    """sha256 (hex) of a network input's float32 bytes (C order): the identity used to keep held-out images
    out of the calibration set."""
    return hashlib.sha256(np.ascontiguousarray(np.asarray(x, np.float32)).tobytes()).hexdigest()


def check_calibration(calibration: Sequence[np.ndarray], input_size: tuple[int, int], *,
                      heldout_digests: Iterable[str] = ()) -> list[np.ndarray]:
    """``calibration`` as float32 ``(3, H, W)`` arrays, checked: at least one, each of shape ``(3, *input_size)``,
    finite and in [0, 1], none whose :func:`input_digest` is in ``heldout_digests``. ``ValueError`` naming
    ``calibration`` and what was expected otherwise."""
    if len(calibration) == 0:
        raise ValueError("calibration: expected at least one training image (float32 (3, H, W)), got none")
    banned = set(heldout_digests)
    out = []
    for i, x in enumerate(calibration):
        a = np.asarray(x, np.float32)
        if a.shape != (3, *input_size):
            raise ValueError(f"calibration[{i}]: shape {a.shape}; expected (3, {input_size[0]}, {input_size[1]})")
        if not np.isfinite(a).all() or a.min() < 0.0 or a.max() > 1.0:
            raise ValueError(f"calibration[{i}]: values outside [0, 1]; expected a network input (RGB / 255)")
        if banned and input_digest(a) in banned:
            raise ValueError(f"calibration[{i}]: a held-out image; calibration must use training images only")
        out.append(a)
    return out


def head_node(onnx_path: Path) -> str:
    """Name of the convolution whose output becomes the graph output :data:`~graspsr_lib.grasp.export.OUTPUT_NAME`
    (through reshapes only); ``ValueError`` naming the file when there is none."""
    import onnx

    graph = onnx.load(str(onnx_path), load_external_data=False).graph
    producer = {out: node for node in graph.node for out in node.output}
    tensor = OUTPUT_NAME
    while tensor in producer:
        node = producer[tensor]
        if node.op_type == "Conv":
            return node.name
        if node.op_type not in ("Reshape", "Identity", "Flatten", "Transpose"):
            break
        tensor = node.input[0]
    raise ValueError(f"{onnx_path}: no Conv produces the output {OUTPUT_NAME!r}; expected an exported detector")


def resolve_exclude(onnx_path: Path, exclude: Sequence[str]) -> list[str]:
    """Node names of ``exclude`` with :data:`HEAD` replaced by :func:`head_node`; ``ValueError`` naming a name
    that is not a node of the graph."""
    import onnx

    names = {node.name for node in onnx.load(str(onnx_path), load_external_data=False).graph.node}
    resolved = [head_node(onnx_path) if n == HEAD else n for n in exclude]
    missing = [n for n in resolved if n not in names]
    if missing:
        raise ValueError(f"QuantConfig.exclude: {missing} are not nodes of {Path(onnx_path).name}")
    return resolved


def float_conv_nodes(onnx_path: Path) -> list[str]:
    """Convolutions of a QDQ graph that run in float: their weight is a float tensor, not the output of a
    ``DequantizeLinear`` (a quantised convolution reads a dequantised int8 weight). Their input and output
    tensors may still pass through the Q/DQ pairs of the quantised nodes around them."""
    import onnx

    graph = onnx.load(str(onnx_path), load_external_data=False).graph
    producer = {out: node.op_type for node in graph.node for out in node.output}
    return [node.name for node in graph.node if node.op_type == "Conv"
            and producer.get(node.input[1]) != "DequantizeLinear"]


@dataclass
class _Reader:
    """ONNX Runtime calibration reader over ``(3, H, W)`` inputs, one image per batch."""

    inputs: list[np.ndarray]
    position: int = field(default=0)

    def get_next(self) -> dict[str, np.ndarray] | None:
        if self.position >= len(self.inputs):
            return None
        self.position += 1
        return {INPUT_NAME: self.inputs[self.position - 1][None]}

    def rewind(self) -> None:
        self.position = 0


def quantise_detector(onnx_path: Path, calibration: Sequence[np.ndarray], out_path: Path, config: QuantConfig, *,
                      heldout_digests: Iterable[str] = (), allow_slow: bool = False, caps: Any = None,
                      ranges_cache: Path | None = None) -> Path:
    """Quantise the exported fp32 detector ``onnx_path`` with ``config`` into ``out_path`` (sidecar copied with
    ``precision`` set), calibrated on ``calibration`` (checked by :func:`check_calibration`).

    ``ranges_cache``: a JSON file of ONNX Runtime's calibration ranges, reused when present (the same method,
    images and symmetry: the caller keys it) and written otherwise. Raises
    :class:`~graspsr_lib.grasp.export.Int8Unsupported` on a CPU without VNNI unless ``allow_slow``.
    """
    refusal = int8_refusal(allow_slow=allow_slow, caps=caps)
    if refusal is not None:
        raise Int8Unsupported(refusal)
    sidecar = read_sidecar(Path(onnx_path))
    size = tuple(int(s) for s in sidecar["config"]["input_size"])
    inputs = check_calibration(calibration, size, heldout_digests=heldout_digests)
    from onnxruntime.quantization import CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(_Reader, CalibrationDataReader):
        pass

    out_path = Path(out_path).resolve()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    source = Path(onnx_path).resolve()
    cache = None if ranges_cache is None else str(Path(ranges_cache).resolve())
    method = {"minmax": CalibrationMethod.MinMax, "percentile": CalibrationMethod.Percentile,
              "entropy": CalibrationMethod.Entropy}[config.calibration]
    extra = {"ActivationSymmetric": config.activation_symmetric,
             "CalibTensorRangeSymmetric": config.activation_symmetric}
    if config.calibration == "percentile":
        extra["CalibPercentile"] = float(config.percentile)
    # ONNX Runtime's pre-processing and calibration leave temporary files (sym_shape_infer_temp.onnx, external
    # weight files) in the working directory: they run in a temporary one.
    with tempfile.TemporaryDirectory(prefix="graspsr_quantise_") as work, contextlib.chdir(work):
        prepared = Path(work) / "prepared.onnx"
        try:
            quant_pre_process(str(source), str(prepared))
        except Exception:  # symbolic shape inference fails on the dynamic batch (as in export.quantize_detector_int8)
            quant_pre_process(str(source), str(prepared), skip_symbolic_shape=True)
        exclude = resolve_exclude(prepared, config.exclude)
        quantize_static(str(prepared), str(out_path), Reader(inputs), quant_format=QuantFormat.QDQ,
                        per_channel=config.per_channel, reduce_range=config.reduce_range,
                        activation_type=QuantType.QInt8 if config.activation_symmetric else QuantType.QUInt8,
                        weight_type=QuantType.QInt8, nodes_to_exclude=exclude, calibrate_method=method,
                        extra_options=extra, calibration_cache_path=cache)
    sidecar["precision"] = {"int8": config.describe(), "config": config.as_dict(), "float_nodes": exclude,
                            "calibration_images": len(inputs), "allow_slow": allow_slow}
    atomic_write_text(out_path.with_suffix(".json"), json.dumps(sidecar, indent=1))
    return out_path


__all__ = ["CALIBRATION_METHODS", "HEAD", "QuantConfig", "check_calibration", "float_conv_nodes", "head_node",
           "input_digest", "quantise_detector", "resolve_exclude"]
