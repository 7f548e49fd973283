"""A second process holding a ``file_lock`` (tests of what another process's lock blocks)."""
from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def lock_held_elsewhere(path: Path, what: str = "run") -> Iterator[subprocess.Popen]:
    """Start a process that takes ``file_lock(path, what=what)`` and sleeps; yield it once it holds the lock.

    The process is killed (and reaped) when the block ends; the test may kill it earlier.
    """
    holder = subprocess.Popen([sys.executable, "-c", (
        "import time; from graspsr_lib.common.locks import file_lock\n"
        f"with file_lock({str(path)!r}, wait=False, what={what!r}):\n"
        "    print('held', flush=True); time.sleep(30)")], stdout=subprocess.PIPE, text=True)
    try:
        if holder.stdout.readline().strip() != "held":
            raise RuntimeError(f"the lock holder for {path} did not take the lock")
        yield holder
    finally:
        holder.kill()
        holder.wait(10)
