"""Safe checkpoints: every ``.pt`` file the library reads is loaded with ``weights_only=True``.

A checkpoint is a dict ``{"format", "kind", **payload}`` of tensors, numbers, strings, lists and dicts
(what torch's restricted unpickler accepts); :func:`load_checkpoint` refuses anything else, names the
file and what was expected, and never runs code from it: a pickle that would call a function
(``__reduce__``) fails in the restricted unpickler before any call is made.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from graspsr_lib.common.atomic import atomic_write_with

CHECKPOINT_FORMAT = 1


class CheckpointError(ValueError):
    """A checkpoint file that is missing, unreadable, of another kind or not a graspsr checkpoint."""


def save_checkpoint(path: Path, kind: str, payload: dict[str, Any]) -> None:
    """Write ``{"format", "kind", **payload}`` atomically (fsynced temporary file, then rename).

    ``payload`` must hold only what ``torch.load(weights_only=True)`` accepts (tensors, numbers,
    strings, bools, None, lists, tuples, dicts); this is checked by reading the bytes back before the rename.
    """
    import io

    import torch

    if "format" in payload or "kind" in payload:
        raise ValueError("checkpoint payload: 'format' and 'kind' are set by save_checkpoint")
    buffer = io.BytesIO()
    torch.save({"format": CHECKPOINT_FORMAT, "kind": kind, **payload}, buffer)
    data = buffer.getvalue()
    try:
        torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any refusal means the payload is not plain data
        raise TypeError(f"checkpoint {path} ({kind}): payload holds objects a safe load refuses ({exc})") from None
    atomic_write_with(Path(path), lambda handle: handle.write(data))


def load_checkpoint(path: Path, kind: str | tuple[str, ...], *, map_location: str = "cpu") -> dict[str, Any]:
    """Read a checkpoint of ``kind`` (or one of several kinds) with ``weights_only=True``.

    Raises :class:`CheckpointError` naming ``path`` for a missing, truncated, corrupt or foreign file, a
    pickle holding code or objects other than plain data, or a checkpoint of another kind or format.
    """
    import pickle

    import torch

    path = Path(path)
    kinds = (kind,) if isinstance(kind, str) else tuple(kind)
    expected = " or ".join(repr(k) for k in kinds)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file (expected a graspsr {expected} checkpoint)")
    try:
        data = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        raise CheckpointError(f"{path}: refused, it holds objects other than tensors and plain values "
                              f"(a safe load never runs them; expected a graspsr {expected} checkpoint): "
                              f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    except Exception as exc:  # noqa: BLE001 - truncated zip, not a torch file, ...
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc}); "
                              f"expected a graspsr {expected} checkpoint written by torch.save") from None
    if not isinstance(data, dict) or "kind" not in data or "format" not in data:
        raise CheckpointError(f"{path}: not a graspsr checkpoint (no 'kind' and 'format' entries); "
                              f"expected a {expected} checkpoint")
    if data["kind"] not in kinds:
        raise CheckpointError(f"{path}: a {data['kind']!r} checkpoint; expected {expected}")
    if data["format"] != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {data['format']!r}; expected {CHECKPOINT_FORMAT}")
    return data
