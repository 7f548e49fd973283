"""What this CPU can do for the numerics (AVX2, AVX-512, VNNI, native bfloat16, AMX), and the precision
to use by default.

Detection reads the ``flags`` line of ``/proc/cpuinfo`` (Linux, x86); where that is missing (another
OS, or an architecture whose cpuinfo has no x86 flags) it asks torch (``torch.backends.cpu`` and the
``torch.cpu._is_*_supported`` probes), and only then: torch is never imported when this module is.

The flags are those the kernel shows a (possibly virtual) machine, so a hypervisor that hides AMX or
``avx512_bf16`` hides it here as well, which is what matters: the instructions cannot be used either.
"""
from __future__ import annotations

import importlib.util
import os
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

Precision = Literal["bf16", "fp32"]

CPUINFO = Path("/proc/cpuinfo")

#: ``/proc/cpuinfo`` flag of each capability recorded (the field names of :class:`CpuCapabilities`).
FLAGS_OF_INTEREST: tuple[str, ...] = (
    "avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_bf16", "amx_tile", "amx_int8",
)


@dataclass(frozen=True)
class CpuCapabilities:
    """The vector and matrix extensions of this CPU that decide how fast fp32, bf16 and int8 run.

    ``source`` says where the flags came from: ``"cpuinfo"`` (``/proc/cpuinfo``), ``"torch"`` (torch's
    probes, where cpuinfo had no x86 flags) or ``"none"`` (neither: every flag ``False``).
    ``torch_capability`` is ``torch.backends.cpu.get_cpu_capability()`` (``"AVX512"``, ``"AVX2"``,
    ``"DEFAULT"``, ...: the widest kernels torch dispatches to), ``None`` when torch was not asked or is absent.
    """

    model_name: str | None
    avx2: bool
    avx512f: bool
    avx512_vnni: bool
    avx_vnni: bool
    avx512_bf16: bool
    amx_bf16: bool
    amx_tile: bool
    amx_int8: bool
    source: Literal["cpuinfo", "torch", "none"]
    torch_capability: str | None = None

    @property
    def native_bf16(self) -> bool:
        """Whether bfloat16 matrix products run in hardware (``avx512_bf16`` or AMX-BF16), not emulated."""
        return self.avx512_bf16 or self.amx_bf16

    def as_record(self) -> dict[str, Any]:
        """Plain JSON values for provenance: every field, ``native_bf16`` and the default precision."""
        return {**asdict(self), "native_bf16": self.native_bf16, "default_precision": default_precision(self)}


def parse_cpuinfo(text: str) -> tuple[str | None, frozenset[str]]:
    """The first ``model name`` and the first ``flags`` set of ``/proc/cpuinfo`` text.

    Returns ``(model_name, flags)``; ``(None, frozenset())`` parts where the text has no such line (on ARM
    the features line is ``Features`` and holds no x86 flags).
    """
    model_name: str | None = None
    flags: frozenset[str] | None = None
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        if not sep:
            continue
        key = key.strip()
        if key == "model name" and model_name is None:
            model_name = value.strip() or None
        elif key == "flags" and flags is None:
            flags = frozenset(value.split())
        if model_name is not None and flags is not None:
            break
    return model_name, flags or frozenset()


def capabilities_from_cpuinfo(text: str, *, torch_capability: str | None = None) -> CpuCapabilities | None:
    """:class:`CpuCapabilities` from ``/proc/cpuinfo`` text; ``None`` when it has no ``flags`` line."""
    model_name, flags = parse_cpuinfo(text)
    if not flags:
        return None
    return CpuCapabilities(model_name=model_name, **{name: name in flags for name in FLAGS_OF_INTEREST},
                           source="cpuinfo", torch_capability=torch_capability)


def _torch_capability() -> str | None:
    """``torch.backends.cpu.get_cpu_capability()``, or ``None`` when torch is not installed."""
    if importlib.util.find_spec("torch") is None:
        return None
    import torch

    return str(torch.backends.cpu.get_cpu_capability())


def _capabilities_from_torch(model_name: str | None, capability: str | None) -> CpuCapabilities:
    """Flags from torch's CPU probes (``torch.cpu._is_*_supported``), or from its capability string alone."""
    probes: dict[str, bool] = {}
    if capability is not None:
        import torch.cpu

        def probe(name: str) -> bool:
            check = getattr(torch.cpu, name, None)
            return bool(check()) if callable(check) else False

        avx512 = probe("_is_avx512_supported") or capability.startswith("AVX512")
        vnni = probe("_is_vnni_supported")
        probes = {
            "avx2": probe("_is_avx2_supported") or avx512 or capability == "AVX2",
            "avx512f": avx512,
            # torch reports VNNI as one probe: AVX512-VNNI on AVX-512 machines, AVX-VNNI otherwise.
            "avx512_vnni": vnni and avx512,
            "avx_vnni": vnni and not avx512,
            "avx512_bf16": probe("_is_avx512_bf16_supported"),
            # torch probes the AMX tile unit; AMX-BF16 and AMX-INT8 come with it on every CPU that has it.
            "amx_tile": probe("_is_amx_tile_supported"),
        }
        probes["amx_bf16"] = probes["amx_int8"] = probes["amx_tile"]
    flags = {name: probes.get(name, False) for name in FLAGS_OF_INTEREST}
    return CpuCapabilities(model_name=model_name, **flags, source="torch" if probes else "none",
                           torch_capability=capability)


@lru_cache(maxsize=None)
def _detect(cpuinfo: str, ask_torch: bool) -> CpuCapabilities:
    path = Path(cpuinfo)
    try:
        text = path.read_text(errors="replace")
    except OSError:
        text = ""
    capability = _torch_capability() if ask_torch else None
    found = capabilities_from_cpuinfo(text, torch_capability=capability)
    if found is not None:
        return found
    model_name, _ = parse_cpuinfo(text)
    if capability is None and not ask_torch and importlib.util.find_spec("torch") is not None:
        capability = _torch_capability()  # no flags to read: torch is the only source left
    return _capabilities_from_torch(model_name, capability)


def cpu_capabilities(*, cpuinfo: Path = CPUINFO, ask_torch: bool = True) -> CpuCapabilities:
    """The capabilities of this CPU (cached per ``cpuinfo`` path and ``ask_torch`` within a process).

    Flags come from ``cpuinfo`` when it has an x86 ``flags`` line, else from torch's probes (torch is
    imported then, whatever ``ask_torch`` says). ``ask_torch`` also records torch's capability string
    (importing torch, about a second the first time); ``ask_torch=False`` keeps a torch-free process
    torch-free whenever cpuinfo suffices.
    """
    return _detect(os.fspath(cpuinfo), ask_torch)


def default_precision(caps: CpuCapabilities | None = None) -> Precision:
    """``"bf16"`` on a CPU with native bfloat16 (``avx512_bf16`` or AMX-BF16), else ``"fp32"``.

    Why: without native bf16, oneDNN and torch emulate it (convert to fp32, compute, convert back), and
    that is several times slower than plain fp32. Measured in this project on an AVX-512 Xeon without
    ``avx512_bf16`` (2 threads, a 3x3 convolution 128->128 channels on 90x90, batch 1): fp32 21.6 ms,
    bf16 autocast 71.9 ms, bf16 weights 69.8 ms (channels-last 69.3 ms), 3.3 times slower. On the
    AMX machine that ran ``results/benchmarks/grasp_detector.json`` bf16 was the fastest mode (Darknet-19
    116 ms per frame folded bf16 channels-last, 319 ms fp32). ``torch.ops.mkldnn._is_mkldnn_bf16_supported``
    is no guide: it is true on any AVX-512 CPU, emulated or not.

    bf16 also changes the numbers (``results/benchmarks/grasp_bf16_accuracy.json``), so this default is
    for inference speed and benchmarks; a computation whose results are compared across machines should
    fix its precision explicitly. ``caps`` defaults to :func:`cpu_capabilities` of this machine.
    """
    caps = cpu_capabilities(ask_torch=False) if caps is None else caps
    return "bf16" if caps.native_bf16 else "fp32"
