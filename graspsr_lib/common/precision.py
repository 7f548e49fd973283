"""The bfloat16 setting of a training or an evaluation: ``"auto"`` (bf16 only where it is native) or fixed.

A setting is ``"auto"``, ``True`` or ``False`` (notebook parameters and profiles spell it ``auto``, ``true``,
``false``). :func:`resolve_bf16` turns it into the bool the code runs with: ``"auto"`` means bf16 on a CPU
with native bfloat16 (``avx512_bf16`` or AMX-BF16, :func:`graspsr_lib.common.cpu.default_precision`) and
fp32 elsewhere, because emulated bf16 runs several times slower than fp32 there; on a CUDA device it means
bf16 where the GPU supports it. The resolved value, not the setting, is what enters configs and cache keys:
a model trained in bf16 is another model than one trained in fp32, so a cache entry made on an AMX machine
is not served to a run that resolves ``"auto"`` to fp32.

Kept out of :mod:`graspsr_lib.common.cpu` (whose code the super-resolution cache keys hash) so that adding
it invalidates no trained model; torch is imported only to resolve ``"auto"`` on a CUDA device.
"""
from __future__ import annotations

from typing import Any, Literal, Union

from graspsr_lib.common.cpu import CpuCapabilities, cpu_capabilities, default_precision

Bf16Setting = Union[bool, Literal["auto"]]
"""``"auto"``, ``True`` (always bf16) or ``False`` (always fp32)."""

BF16_CHOICES: tuple[str, ...] = ("auto", "true", "false")
"""The words of a bf16 setting in a notebook parameter or a profile."""


PRECISION_WORDS: dict[str, bool] = {"bf16": True, "fp32": False}
"""The precision names accepted as well (the super-resolution notebooks' ``precision: auto | fp32 | bf16``)."""


def parse_bf16(value: Any, *, name: str = "bf16") -> Bf16Setting:
    """``value`` as a :data:`Bf16Setting`: a bool, one of :data:`BF16_CHOICES` or of :data:`PRECISION_WORDS`
    (any case, as text).

    Raises ``ValueError`` naming the parameter ``name`` and the accepted values otherwise.
    """
    if isinstance(value, bool):
        return value
    word = value.strip().lower() if isinstance(value, str) else None
    if word in BF16_CHOICES:
        return "auto" if word == "auto" else word == "true"
    if word in PRECISION_WORDS:
        return PRECISION_WORDS[word]
    raise ValueError(f"{name} = {value!r}: expected one of {list(BF16_CHOICES)} (or a bool, or "
                     f"{' / '.join(PRECISION_WORDS)})")


def _cuda_bf16() -> bool:
    """Whether the current CUDA device runs bfloat16 (``torch.cuda.is_bf16_supported()``)."""
    import torch

    return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())


def resolve_bf16(value: Any, *, device: str = "cpu", caps: CpuCapabilities | None = None,
                 name: str = "bf16") -> bool:
    """The bool to run with for the setting ``value`` (see :func:`parse_bf16`) on ``device``.

    ``"auto"`` on ``"cpu"``: ``default_precision(caps) == "bf16"`` (``caps``: this CPU by default); on a
    ``"cuda..."`` device: whether that GPU supports bf16. ``True`` and ``False`` are returned as given.
    """
    setting = parse_bf16(value, name=name)
    if setting != "auto":
        return bool(setting)
    if str(device).startswith("cuda"):
        return _cuda_bf16()
    if str(device) != "cpu":
        raise ValueError(f"device = {device!r}: expected 'cpu' or 'cuda[:N]' to resolve {name} = 'auto'")
    return default_precision(caps) == "bf16"


def precision_record(value: Any, *, device: str = "cpu", caps: CpuCapabilities | None = None,
                     name: str = "bf16") -> dict[str, Any]:
    """What goes in a result's protocol: the setting as given, the resolved precision and why.

    Keys: ``setting`` (``"auto"``, ``True``, ``False``), ``bf16`` (the resolved bool), ``precision``
    (``"bf16"`` / ``"fp32"``), ``device``, and for a CPU ``cpu_model`` and ``native_bf16``.
    """
    setting = parse_bf16(value, name=name)
    bf16 = resolve_bf16(setting, device=device, caps=caps, name=name)
    record: dict[str, Any] = {"setting": setting, "bf16": bf16, "precision": "bf16" if bf16 else "fp32",
                              "device": str(device)}
    if not str(device).startswith("cuda"):
        found = cpu_capabilities(ask_torch=False) if caps is None else caps
        record.update(cpu_model=found.model_name, native_bf16=found.native_bf16)
    if setting == "auto":
        record["rule"] = ("auto: bf16 only where it is native (CPU avx512_bf16 or AMX-BF16; a CUDA GPU that "
                          "supports bf16), fp32 elsewhere")
    return record
