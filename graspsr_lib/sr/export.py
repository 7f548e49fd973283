"""ONNX export of SR modules and EMBSR chains, and chains run by ONNX Runtime / OpenVINO.

Each module of a chain is exported on its own (input ``lr`` float32 ``(N, 3, h, w)`` in [0, 1], output
``sr`` float32 ``(N, 3, s h, s w)``; ``N``, ``h`` and ``w`` dynamic where the network allows it. EDSR-PP's
pyramid pooling pools to bins of the input size, which the TorchScript exporter writes only for a fixed
size (and torch's dynamo exporter, tried too, writes a graph that is exact only at the traced size): those
modules get one graph per input size met, exported on first use in a second or two); the chain
itself is not a graph: :func:`onnx_chain` returns a :class:`~graspsr_lib.sr.embsr.Chain` whose modules'
networks are :class:`OnnxSRNetwork` wrappers, so that tiling, the 8-variant self-ensemble, the rounding to
8 bit between modules and the progress hooks are exactly torch's (:func:`graspsr_lib.sr.embsr.run_chain`).

Every ``<module>.onnx`` has a sidecar ``<module>.json``: scale, channels, value range, the network and its
training config, the module's fingerprint and cache key record (its provenance), the exporting package
versions; a chain export adds ``chain.json`` (the modules in order, the self-ensemble flag).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import warnings
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any

import torch
import torch.nn as nn

from graspsr_lib import paths
from graspsr_lib.common.atomic import atomic_write_text
from graspsr_lib.common.onnx_runtime import OnnxSession, check_backend
from graspsr_lib.common.provenance import package_versions
from graspsr_lib.sr.embsr import Chain
from graspsr_lib.sr.training import TrainedModule

SIDECAR_FORMAT = ("graspsr-onnx-sr-module", 1)
CHAIN_FILE = "chain.json"
OPSET = 17
INPUT_NAME, OUTPUT_NAME = "lr", "sr"
EXPORT_PACKAGES: tuple[str, ...] = ("torch", "onnx", "onnxruntime", "openvino", "onnxscript")
#: Side of the example input the graph is traced with (any size runs afterwards).
EXAMPLE_SIDE = 24


def module_sidecar(name: str, module: TrainedModule, *, shape: tuple[int, int] | None) -> dict[str, Any]:
    """The sidecar record of the exported module ``name``; ``shape``: the fixed ``(h, w)`` of its graph, or
    ``None`` for a graph of dynamic size (see the module docstring)."""
    config = module.config
    h, w = ("h", "w") if shape is None else shape
    return {
        "format": SIDECAR_FORMAT[0], "version": SIDECAR_FORMAT[1], "name": name,
        "scale": config.scale, "network": config.network, "network_kwargs": dict(config.network_kwargs),
        "dynamic_size": shape is None,
        "input": {"name": INPUT_NAME, "shape": ["N", 3, h, w], "dtype": "float32", "channels": "RGB",
                  "values": "RGB in [0, 1] (uint8 / 255), no normalisation outside the graph"},
        "output": {"name": OUTPUT_NAME, "shape": ["N", 3, f"{config.scale} x {h}", f"{config.scale} x {w}"],
                   "values": "RGB in [0, 1] before clipping; clip, x255 and round half up for 8 bit"},
        "opset": OPSET,
        "packages": package_versions(EXPORT_PACKAGES),
        "provenance": {"fingerprint": module.fingerprint, "data_fingerprint": module.data_fingerprint,
                       "iterations_done": module.iterations_done,
                       "folder": None if module.path is None else paths.display_path(Path(module.path)),
                       "cache_key": module.key_record},
    }


def sliced_adaptive_avg_pool2d(x: torch.Tensor, output_size: int | tuple[int, int]) -> torch.Tensor:
    """``F.adaptive_avg_pool2d`` as explicit slices and means, for a fixed input size (traced as constants).

    Bin ``i`` of ``b`` along a side of length ``L`` averages ``[floor(i L / b), ceil((i + 1) L / b))``, torch's
    rule; the TorchScript exporter cannot write adaptive pooling to bins that do not divide the input."""
    out_h, out_w = (output_size, output_size) if isinstance(output_size, int) else output_size
    height, width = int(x.shape[-2]), int(x.shape[-1])
    rows = []
    for i in range(out_h):
        y0, y1 = (i * height) // out_h, -(-((i + 1) * height) // out_h)
        cols = []
        for j in range(out_w):
            x0, x1 = (j * width) // out_w, -(-((j + 1) * width) // out_w)
            cols.append(x[..., y0:y1, x0:x1].mean(dim=(-2, -1), keepdim=True))
        rows.append(torch.cat(cols, dim=-1))
    return torch.cat(rows, dim=-2)


@contextmanager
def _exportable_pyramid_pooling() -> Iterator[None]:
    """Within the block, EDSR-PP's pyramid pooling uses :func:`sliced_adaptive_avg_pool2d` (same values)."""
    import importlib

    import torch.nn.functional as functional

    edsr_pp = importlib.import_module("graspsr_lib.sr.networks.edsr_pp")  # the module (the package exports a function of that name)

    class Functional:
        def __getattr__(self, name: str) -> Any:
            return sliced_adaptive_avg_pool2d if name == "adaptive_avg_pool2d" else getattr(functional, name)

    original = edsr_pp.F
    edsr_pp.F = Functional()  # type: ignore[assignment]
    try:
        yield
    finally:
        edsr_pp.F = original


def export_sr_network(network: nn.Module, path: Path, *, shape: tuple[int, int] | None = None) -> Path:
    """Write the fp32 network ``network`` (eval mode) to ``path`` (TorchScript exporter): dynamic batch, and
    dynamic height and width when ``shape`` is ``None``, else the fixed input size ``shape = (h, w)`` (with
    EDSR-PP's adaptive pooling written as slices, :func:`sliced_adaptive_avg_pool2d`). Exporter errors
    propagate (a network with shape-dependent layers fails without ``shape``)."""
    path = Path(path)
    if path.suffix != ".onnx":
        raise ValueError(f"{path}: expected an output file name ending in .onnx")
    path.parent.mkdir(parents=True, exist_ok=True)
    staged = path.with_name(f".{path.name}.partial")
    example = torch.rand(1, 3, *(shape or (EXAMPLE_SIDE, EXAMPLE_SIDE + 4)))
    axes = ({INPUT_NAME: {0: "N", 2: "h", 3: "w"}, OUTPUT_NAME: {0: "N", 2: "H", 3: "W"}} if shape is None
            else {INPUT_NAME: {0: "N"}, OUTPUT_NAME: {0: "N"}})
    was_training = network.training
    network.eval()
    try:
        with warnings.catch_warnings(), (_exportable_pyramid_pooling() if shape is not None else nullcontext()):
            warnings.simplefilter("ignore")
            torch.onnx.export(network, (example,), str(staged), dynamo=False, input_names=[INPUT_NAME],
                              output_names=[OUTPUT_NAME], opset_version=OPSET, dynamic_axes=axes)
    except Exception:
        staged.unlink(missing_ok=True)
        raise
    finally:
        network.train(was_training)
    staged.replace(path)
    return path


def shaped_name(name: str, shape: tuple[int, int] | None) -> str:
    """``<name>.onnx`` for a dynamic-size graph, ``<name>_<h>x<w>.onnx`` for a fixed one."""
    return f"{name}.onnx" if shape is None else f"{name}_{shape[0]}x{shape[1]}.onnx"


def export_sr_module(name: str, module: TrainedModule, folder: Path, *,
                     shape: tuple[int, int] | None = None) -> Path:
    """``folder/<name>.onnx`` (dynamic size) and its sidecar ``.json``; when the network cannot be exported
    with a dynamic size (EDSR-PP's pyramid pooling), ``folder/<name>_<h>x<w>.onnx`` at ``shape`` (default
    ``(EXAMPLE_SIDE, EXAMPLE_SIDE)``) instead. ``shape`` given: that fixed size directly. Returns the path."""
    if shape is None:
        try:
            path = export_sr_network(module.model, Path(folder) / shaped_name(name, None))
        except Exception:  # noqa: BLE001 - the TorchScript exporter raises several types
            shape = (EXAMPLE_SIDE, EXAMPLE_SIDE)
        else:
            atomic_write_text(path.with_suffix(".json"), json.dumps(module_sidecar(name, module, shape=None), indent=1))
            return path
    path = export_sr_network(module.model, Path(folder) / shaped_name(name, shape), shape=shape)
    atomic_write_text(path.with_suffix(".json"), json.dumps(module_sidecar(name, module, shape=shape), indent=1))
    return path


def export_chain(chain: Chain, folder: Path) -> Path:
    """Every module of ``chain`` (:func:`export_sr_module`) and ``folder/chain.json``; returns the latter."""
    folder = Path(folder)
    written = [export_sr_module(name, module, folder) for name, module in chain.modules]
    record = {"name": chain.name, "scale": chain.scale, "self_ensemble": chain.self_ensemble,
              "modules": [{"name": name, "onnx": path.name, "fingerprint": module.fingerprint,
                           "dynamic_size": path.name == shaped_name(name, None)}
                          for (name, module), path in zip(chain.modules, written)],
              "fixed_size_note": "a module without dynamic_size has one graph per input size, <name>_<h>x<w>.onnx, "
                                 "exported on first use (graspsr_lib.sr.export.OnnxSRNetwork)",
              "chaining": "each module's output is clipped and rounded to 8 bit before the next, tiled, with the "
                          "self-ensemble per tile when self_ensemble (graspsr_lib.sr.embsr.run_chain)"}
    target = folder / CHAIN_FILE
    atomic_write_text(target, json.dumps(record, indent=1))
    return target


class OnnxSRNetwork(nn.Module):
    """A trained SR module's network run by ONNX Runtime or OpenVINO behind torch's module interface.

    ``forward`` takes and returns CPU float tensors ``(N, 3, h, w)`` -> ``(N, 3, s h, s w)`` (no gradient).
    The graph is ``folder/<name>.onnx`` when the network exports with a dynamic size; otherwise one graph
    per input size met, ``folder/<name>_<h>x<w>.onnx``, exported from ``module`` on first use (a tiled image
    meets a few sizes: the tile, the edge tiles, their transposes under the self-ensemble). It has no
    parameters (tiling then keeps tensors on the CPU) and calls forward hooks as any module.
    """

    def __init__(self, name: str, module: TrainedModule, folder: Path, backend: str, *,
                 threads: int | None = None) -> None:
        super().__init__()
        check_backend(backend, allow_auto=False)
        self.name, self.folder, self.backend, self.threads = name, Path(folder), backend, threads
        self._module = [module]  # in a list: not registered, so this wrapper has no parameters
        self._sessions: dict[tuple[int, int] | None, OnnxSession] = {}
        dynamic = self.folder / shaped_name(name, None)
        if not dynamic.is_file() and not any(self.folder.glob(f"{name}_*x*.onnx")):
            export_sr_module(name, module, self.folder)
        if dynamic.is_file():
            self._sessions[None] = OnnxSession(dynamic, backend, threads=threads)

    def session(self, shape: tuple[int, int]) -> OnnxSession:
        """The session for inputs of ``shape = (h, w)`` (exported now when there is none yet)."""
        if None in self._sessions:
            return self._sessions[None]
        if shape not in self._sessions:
            path = self.folder / shaped_name(self.name, shape)
            if not path.is_file():
                export_sr_module(self.name, self._module[0], self.folder, shape=shape)
            self._sessions[shape] = OnnxSession(path, self.backend, threads=self.threads)
        return self._sessions[shape]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.from_numpy(self.session((int(x.shape[-2]), int(x.shape[-1]))).run(
            x.detach().cpu().float().numpy()))


def chain_export_dir(chain: Chain) -> Path:
    """``<cache>/onnx_exports/<digest of the modules' fingerprints and package versions>``: where
    ``graspsr upscale --backend`` keeps a chain's export."""
    digest = hashlib.sha256(json.dumps([[n, m.fingerprint] for n, m in chain.modules]
                                       + [package_versions(EXPORT_PACKAGES), SIDECAR_FORMAT]).encode()).hexdigest()
    return paths.cache_dir() / "onnx_exports" / f"sr_{digest[:16]}"


def onnx_chain(chain: Chain, backend: str, folder: Path | None = None, *, threads: int | None = None) -> Chain:
    """``chain`` itself for torch; otherwise the same chain with each module's network replaced by an
    :class:`OnnxSRNetwork` of its export in ``folder`` (default :func:`chain_export_dir`; exported there
    when missing)."""
    check_backend(backend, allow_auto=False)
    if backend == "torch":
        return chain
    folder = Path(folder) if folder is not None else chain_export_dir(chain)
    if not (folder / CHAIN_FILE).is_file():
        export_chain(chain, folder)
    networks: dict[str, OnnxSRNetwork] = {}
    modules = []
    for name, module in chain.modules:
        if name not in networks:
            networks[name] = OnnxSRNetwork(name, module, folder, backend, threads=threads)
        modules.append((name, dataclasses.replace(module, model=networks[name])))
    return dataclasses.replace(chain, modules=tuple(modules))


def upscale_chain(chain: Chain, requested: str, *, tile: int, threads: int | None = None) -> tuple[Chain, Any]:
    """The chain ``graspsr upscale --backend requested`` runs and its
    :class:`~graspsr_lib.common.onnx_runtime.BackendChoice`; ``auto`` times the first module on one
    ``tile``-sized input (capped at 64 px) with torch and each available ONNX runtime, once per machine
    and chain (recorded)."""
    from graspsr_lib.common.onnx_runtime import BackendChoice, choose_backend

    check_backend(requested)
    if requested == "torch":
        return chain, BackendChoice("torch", requested, "torch as requested")
    if requested != "auto":
        choice = choose_backend(requested, model_key="", timers={})
        return onnx_chain(chain, requested, threads=threads), choice
    name, first = chain.modules[0]
    side = min(int(tile), 64)
    example = torch.rand(1, 3, side, side)

    def torch_timer() -> Any:
        def call() -> None:
            with torch.no_grad():
                first.model.eval()(example)
        return call

    def onnx_timer(backend: str) -> Any:
        def make() -> Any:
            network = OnnxSRNetwork(name, first, chain_export_dir(chain), backend, threads=threads)
            return lambda: network(example)
        return make

    key = "sr:" + ",".join(m.fingerprint for _, m in chain.modules) + f":{side}"
    choice = choose_backend("auto", model_key=key, timers={"torch": torch_timer, "onnxruntime": onnx_timer("onnxruntime"),
                                                           "openvino": onnx_timer("openvino")}, threads=threads)
    return (chain if choice.backend == "torch" else onnx_chain(chain, choice.backend, threads=threads)), choice


def run_export_sr(args: Any) -> int:
    """``graspsr export sr --scale N``: the trained chain's modules as ``<out-dir>/<module>.onnx`` + ``.json``
    and ``chain.json``; prints the paths. 2 with a one-line error for a user error."""
    import sys

    from graspsr_lib.sr.upscale import load_trained_chain

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chain, record = load_trained_chain(args.scale, profile=args.profile)
        for message in record.get("warnings", []):
            print(f"graspsr export: warning: {message}", file=sys.stderr)
        target = export_chain(chain, Path(args.out_dir))
    except (FileNotFoundError, ValueError, OSError) as error:
        print(f"graspsr export: error: {error}", file=sys.stderr)
        return 2
    for name, _ in chain.modules:
        print(Path(args.out_dir) / f"{name}.onnx")
    print(target)
    return 0
