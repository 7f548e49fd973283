"""Advisory file locks (``flock``): one writer per cache entry, one run per notebook and results folder.

The lock is held by an open file descriptor, so it is released by the kernel when its process dies,
however it dies (a SIGKILL included): a lock can never outlive its holder.
"""
from __future__ import annotations

import fcntl
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class LockHeld(RuntimeError):
    """Another live process holds the lock (raised by ``file_lock(wait=False)``)."""


def _holder(path: Path) -> str:
    try:
        text = path.read_text().strip()
    except OSError:
        return "another process"
    return f"process {text}" if text else "another process"


@contextmanager
def file_lock(path: Path, *, wait: bool, what: str, timeout_s: float | None = None) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` (created) for the block.

    ``wait=False`` raises :class:`LockHeld` at once when another process holds it, naming ``what`` and the
    holder's pid; ``wait=True`` blocks (up to ``timeout_s`` when given, then :class:`LockHeld`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if not wait or (deadline is not None and time.monotonic() > deadline):
                    raise LockHeld(f"{what} is in use by {_holder(path)} (lock {path}); wait for it to "
                                   "finish or stop it") from None
                time.sleep(0.1)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
