"""Atomic file and folder replacement: a failed or killed run never leaves half-written outputs.

Every writer of the library goes through :func:`atomic_write_bytes` (or :func:`atomic_write_with`):
the data goes to a temporary file in the destination's folder, is flushed and fsynced, then renamed
over the destination, and the folder is fsynced so the rename survives a crash.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def fsync_folder(folder: Path) -> None:
    """fsync the directory entry table of ``folder`` (makes a rename durable); no-op where unsupported."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_with(path: Path, write: Callable[[BinaryIO], None]) -> None:
    """Call ``write(handle)`` on a temporary file beside ``path``, fsync it, then rename it over ``path``.

    On any error (or interruption) the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_folder(path.parent)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write_with`)."""
    atomic_write_with(path, lambda handle: handle.write(data))


def atomic_write_text(path: Path, text: str) -> None:
    """UTF-8 text variant of :func:`atomic_write_bytes` (newlines written as ``\\n``)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def recover_folder(target: Path) -> None:
    """Put back ``.<name>.old`` when a kill during :func:`replace_folder` left ``target`` missing."""
    old = target.with_name(f".{target.name}.old")
    if old.exists() and not target.exists():
        os.replace(old, target)


def replace_folder(staged: Path, target: Path) -> None:
    """Move the complete folder ``staged`` to ``target``, replacing what was there.

    The previous ``target`` is renamed aside (``.<name>.old``) and deleted only after the new folder is
    in place. A process killed between the two renames leaves only ``.<name>.old``; the next call puts
    it back before anything else, so complete old results are never lost.
    """
    if not staged.is_dir():
        raise FileNotFoundError(f"staged folder {staged} does not exist")
    target.parent.mkdir(parents=True, exist_ok=True)
    recover_folder(target)
    old = target.with_name(f".{target.name}.old")
    if old.exists():
        shutil.rmtree(old)
    if target.exists():
        os.replace(target, old)
    os.replace(staged, target)
    fsync_folder(target.parent)
    if old.exists():
        shutil.rmtree(old)
