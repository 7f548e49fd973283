"""Inference runtimes as a choice: torch, ONNX Runtime or OpenVINO, and the choice of the fastest one.

An exported network (an ``.onnx`` file, see :mod:`graspsr_lib.grasp.export` and :mod:`graspsr_lib.sr.export`)
runs through an :class:`OnnxSession`: float32 ``(N, C, H, W)`` numpy in, the graph's first output as float32
numpy out, on ``threads`` CPU threads. ONNX Runtime (``CPUExecutionProvider``) and OpenVINO (``CPU`` device,
reading the ONNX file directly) are the two runtimes. A session computes in fp32 unless asked otherwise
(``precision``): OpenVINO is told ``INFERENCE_PRECISION_HINT: f32``, since on a CPU with native bf16
(avx512_bf16 or AMX) it would pick bf16 by itself and its outputs would no longer match torch's (grasp
corners moved by up to 0.09 px, SR outputs by up to 0.004 on a [0, 1] scale, measured on an AMD EPYC with
avx512_bf16). ``precision="auto"`` (bf16 where :func:`graspsr_lib.common.cpu.default_precision` says so)
is for speed measurements that state their precision.

``auto`` (:func:`choose_backend`) is the fastest runtime available on this machine for one model: a short
timing of torch against every available ONNX runtime, done once and recorded as JSON in
``<cache>/backend_choice/<digest>.json`` keyed by the CPU model, the package versions and the model's key;
torch whenever nothing else is available (the reason is recorded) or nothing else is faster.

The runtimes are imported inside the functions, so importing this module costs nothing.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import statistics
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.common.cpu import cpu_capabilities, default_precision
from graspsr_lib.common.provenance import package_versions

#: The runtimes, torch first (the reference).
BACKENDS: tuple[str, ...] = ("torch", "onnxruntime", "openvino")
#: What ``--backend`` accepts: a runtime, or ``auto`` (:func:`choose_backend`).
BACKEND_CHOICES: tuple[str, ...] = (*BACKENDS, "auto")
#: The Python module of each ONNX runtime.
RUNTIME_MODULES: dict[str, str] = {"onnxruntime": "onnxruntime", "openvino": "openvino"}
#: Packages whose versions key a recorded choice (a new runtime version may change the winner).
CHOICE_PACKAGES: tuple[str, ...] = ("torch", "onnx", "onnxruntime", "openvino", "numpy")
CHOICE_FOLDER = "backend_choice"
#: What :class:`OnnxSession` accepts as ``precision``.
SESSION_PRECISIONS: tuple[str, ...] = ("fp32", "bf16", "auto")


def check_backend(name: str, *, allow_auto: bool = True) -> str:
    """``name`` when it is one of :data:`BACKEND_CHOICES` (``auto`` only with ``allow_auto``); ``ValueError``
    naming the accepted values otherwise."""
    accepted = BACKEND_CHOICES if allow_auto else BACKENDS
    if name not in accepted:
        raise ValueError(f"backend {name!r}: expected one of {', '.join(accepted)}")
    return name


def unavailable_reason(backend: str) -> str | None:
    """Why ``backend`` cannot run here (its package cannot be imported), or ``None`` when it can.

    torch is always available (the project depends on it)."""
    check_backend(backend, allow_auto=False)
    if backend == "torch":
        return None
    module = RUNTIME_MODULES[backend]
    try:
        importlib.import_module(module)
    except ImportError as error:
        return f"{backend}: the {module!r} package cannot be imported ({error})"
    return None


def available_backends() -> list[str]:
    """The runtimes that can run here, torch first."""
    return [name for name in BACKENDS if unavailable_reason(name) is None]


class OnnxSession:
    """One ONNX graph loaded by ONNX Runtime or OpenVINO on the CPU.

    :meth:`run` takes float32 ``(N, C, H, W)`` (the graph's one input) and returns its first output as
    float32 numpy. ``threads``: intra-op CPU threads (``None``: the runtime's default). ``precision``
    (:data:`SESSION_PRECISIONS`): ``"fp32"`` (default; the outputs match torch in fp32 on any CPU),
    ``"bf16"`` (OpenVINO only) or ``"auto"`` (OpenVINO in bf16 on a CPU with native bf16, else fp32;
    ONNX Runtime's CPU provider always computes in fp32). :attr:`precision` is what it computes in.
    """

    def __init__(self, path: Path, backend: str, *, threads: int | None = None, precision: str = "fp32") -> None:
        if precision not in SESSION_PRECISIONS:
            raise ValueError(f"precision={precision!r}; expected one of {', '.join(SESSION_PRECISIONS)}")
        if precision == "bf16" and backend == "onnxruntime":
            raise ValueError("precision='bf16': ONNX Runtime's CPU provider computes in fp32; use openvino for bf16")
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no ONNX file there")
        if backend not in RUNTIME_MODULES:
            raise ValueError(f"backend {backend!r}: an ONNX session runs on {', '.join(RUNTIME_MODULES)}")
        reason = unavailable_reason(backend)
        if reason is not None:
            raise ValueError(reason)
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise ValueError(f"threads={threads!r}; expected a positive integer or None")
        self.path, self.backend, self.threads = path, backend, threads
        self.precision = "fp32"
        if backend == "onnxruntime":
            import onnxruntime as ort

            options = ort.SessionOptions()
            if threads is not None:
                options.intra_op_num_threads = threads
                options.inter_op_num_threads = 1
            options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
            self._session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
            self.input_name = self._session.get_inputs()[0].name
            self._run: Callable[[np.ndarray], np.ndarray] = (
                lambda x: self._session.run(None, {self.input_name: x})[0])
        else:
            import openvino as ov

            self.precision = default_precision() if precision == "auto" else precision
            config: dict[str, Any] = {"INFERENCE_PRECISION_HINT": "bf16" if self.precision == "bf16" else "f32"}
            if threads is not None:
                config["INFERENCE_NUM_THREADS"] = threads
            compiled = ov.Core().compile_model(str(path), "CPU", config)
            self.input_name = compiled.inputs[0].get_any_name()
            request = compiled.create_infer_request()
            self._run = lambda x: np.array(request.infer({0: x})[compiled.outputs[0]], dtype=np.float32)

    def run(self, x: np.ndarray) -> np.ndarray:
        """The graph's first output for float32 ``x`` (converted to contiguous float32 first)."""
        return np.asarray(self._run(np.ascontiguousarray(x, dtype=np.float32)), dtype=np.float32)

    def describe(self) -> dict[str, Any]:
        """Backend, file, threads and compute precision, for provenance."""
        return {"backend": self.backend, "onnx": paths.display_path(self.path), "threads": self.threads,
                "precision": self.precision, "version": package_versions((RUNTIME_MODULES[self.backend],))}


@dataclass
class BackendChoice:
    """The runtime chosen for one model, and why.

    ``backend``: the runtime; ``requested``: what was asked (a runtime or ``auto``); ``reason``: one
    sentence; ``timings_ms``: median milliseconds per call of each runtime timed (``auto`` only);
    ``unavailable``: the reason of each runtime that could not run; ``record``: the JSON file of a recorded
    ``auto`` choice (``None`` otherwise).
    """

    backend: str
    requested: str
    reason: str
    timings_ms: dict[str, float] = field(default_factory=dict)
    unavailable: dict[str, str] = field(default_factory=dict)
    record: str | None = None

    def as_record(self) -> dict[str, Any]:
        """Plain JSON values."""
        return asdict(self)


def choice_key(model_key: str, *, threads: int | None) -> dict[str, Any]:
    """What a recorded ``auto`` choice depends on: the CPU model and flags, thread count, the
    :data:`CHOICE_PACKAGES` versions and ``model_key`` (e.g. the checkpoint's sha256 and input size)."""
    caps = cpu_capabilities(ask_torch=False)
    return {"cpu_model": caps.model_name, "cpu_flags": {k: v for k, v in caps.as_record().items() if isinstance(v, bool)},
            "threads": threads, "packages": package_versions(CHOICE_PACKAGES), "model_key": model_key}


def choice_path(key: Mapping[str, Any], root: Path | None = None) -> Path:
    """``<root or paths.cache_dir()>/backend_choice/<first 16 hex of sha256(key)>.json``."""
    digest = hashlib.sha256(json.dumps(dict(key), sort_keys=True).encode("utf-8")).hexdigest()[:16]
    return (Path(root) if root is not None else paths.cache_dir()) / CHOICE_FOLDER / f"{digest}.json"


def median_ms(call: Callable[[], Any], *, repeats: int, warmup: int = 1) -> float:
    """Median wall milliseconds of ``call()`` over ``repeats`` timed calls after ``warmup`` untimed ones."""
    for _ in range(warmup):
        call()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        times.append(1000.0 * (time.perf_counter() - start))
    return statistics.median(times)


def choose_backend(
    requested: str,
    *,
    model_key: str,
    timers: Mapping[str, Callable[[], Callable[[], Any]]],
    threads: int | None = None,
    repeats: int = 5,
    root: Path | None = None,
) -> BackendChoice:
    """The runtime to use for one model.

    ``requested``: a runtime (checked to be available: ``ValueError`` with the reason when it is not) or
    ``auto``. ``timers``: for each runtime that can be timed, a factory returning a zero-argument call
    that runs the model once on an example input (the factory may export the graph; an exception from it
    counts that runtime out, its reason recorded). For ``auto``, a choice recorded earlier under the same
    :func:`choice_key` is reused; otherwise every available runtime in ``timers`` is timed (median of
    ``repeats`` after one warm-up call, interleaved rounds), the fastest wins, torch on ties or when it is
    the only one, and the result is written to :func:`choice_path`.
    """
    check_backend(requested)
    if requested != "auto":
        reason = unavailable_reason(requested)
        if reason is not None:
            raise ValueError(f"--backend {requested}: {reason}; use --backend torch or auto")
        return BackendChoice(requested, requested, f"{requested} as requested")
    key = choice_key(model_key, threads=threads)
    path = choice_path(key, root)
    if path.is_file():
        try:
            recorded = json.loads(path.read_text())
            choice = BackendChoice(**recorded["choice"])
            if unavailable_reason(choice.backend) is None:
                choice.reason = f"{choice.reason} (recorded in {paths.display_path(path)})"
                return choice
        except (OSError, json.JSONDecodeError, KeyError, TypeError):
            pass  # an unreadable record is measured again and rewritten
    unavailable = {name: reason for name in BACKENDS if (reason := unavailable_reason(name)) is not None}
    calls: dict[str, Callable[[], Any]] = {}
    for name in BACKENDS:
        if name in unavailable or name not in timers:
            continue
        try:
            calls[name] = timers[name]()
            calls[name]()  # warm-up (the first call of a runtime compiles)
        except Exception as error:  # noqa: BLE001 - any failure of a runtime counts it out, with the reason
            unavailable[name] = f"{name}: failed on this model ({type(error).__name__}: {error})"
            calls.pop(name, None)
    if "torch" not in calls:
        raise ValueError(f"choose_backend: torch must be timed (timers has {sorted(timers)}; "
                         f"{unavailable.get('torch', '')})")
    samples: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, call in calls.items():
            samples[name].append(median_ms(call, repeats=1, warmup=0))
    timings = {name: statistics.median(values) for name, values in samples.items()}
    best = min(timings, key=lambda name: (timings[name], name != "torch"))
    others = ", ".join(f"{name} {ms:.1f} ms" for name, ms in timings.items())
    reason = (f"fastest measured on this machine ({others})" if len(timings) > 1
              else f"the only runtime available ({'; '.join(unavailable.values())})")
    choice = BackendChoice(best, "auto", reason, timings, unavailable, paths.display_path(path))
    atomic_write_text(path, json.dumps({"key": key, "choice": choice.as_record(),
                                        "measured_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())},
                                       indent=1, sort_keys=True))
    return choice
