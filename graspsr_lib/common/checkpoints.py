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
    path = Path(path)
    kinds = (kind,) if isinstance(kind, str) else tuple(kind)
    expected = " or ".join(repr(k) for k in kinds)
    data = safe_load(path, f"a graspsr {expected} checkpoint", map_location=map_location)
    if not isinstance(data, dict) or "kind" not in data or "format" not in data:
        raise CheckpointError(f"{path}: not a graspsr checkpoint (no 'kind' and 'format' entries); "
                              f"expected a {expected} checkpoint")
    if data["kind"] not in kinds:
        raise CheckpointError(f"{path}: a {data['kind']!r} checkpoint; expected {expected}")
    if data["format"] != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {data['format']!r}; expected {CHECKPOINT_FORMAT}")
    return data


def safe_load(path: Path, expected: str, *, map_location: str = "cpu") -> Any:
    """``torch.load(path, weights_only=True)``; :class:`CheckpointError` naming ``path`` and ``expected``
    (what the caller wanted, e.g. ``"a graspsr 'detector' checkpoint"``) for a missing, truncated, corrupt
    or foreign file, or a pickle holding code or objects other than plain data (never run).

    For readers of layouts older than :func:`save_checkpoint`'s; new code calls :func:`load_checkpoint`.
    """
    import pickle
    import zipfile

    import torch

    path = Path(path)
    if not path.is_file():
        what = "a folder" if path.is_dir() else "no such file"
        raise CheckpointError(f"{path}: {what}; expected {expected} (a .pt file)")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        if not zipfile.is_zipfile(path):
            raise CheckpointError(f"{path}: not a readable checkpoint (not the zip archive torch.save writes; "
                                  f"{_unpickling_reason(exc)}); expected {expected}") from None
        raise CheckpointError(f"{path}: refused, it holds objects other than tensors and plain values "
                              f"(a safe load never runs them; expected {expected}): "
                              f"{_unpickling_reason(exc)}") from None
    except Exception as exc:  # noqa: BLE001 - truncated zip, not a torch file, ...
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc}); "
                              f"expected {expected} written by torch.save") from None


def _unpickling_reason(error: Exception) -> str:
    """The informative line of torch's weights-only refusal (``Trying to load unsupported GLOBAL posix.system
    ...``, ``Unsupported operand 110``) rather than its generic first paragraph."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    for line in lines:
        if "GLOBAL" in line or line.startswith("Unsupported"):
            return line
    return lines[0] if lines else type(error).__name__
