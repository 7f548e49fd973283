"""File locks released by the kernel with their holder; processes that end with their parent."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from graspsr_lib.common.locks import LockHeld, file_lock
from tests.lock_holder import lock_held_elsewhere


def test_second_holder_is_refused_naming_the_first(tmp_path):
    lock = tmp_path / "x.lock"
    with lock_held_elsewhere(lock, "run of 01") as holder:
        with pytest.raises(LockHeld, match=f"run of 01 is in use by process {holder.pid}"):
            with file_lock(lock, wait=False, what="run of 01"):
                pass
        with pytest.raises(LockHeld):
            with file_lock(lock, wait=True, what="run of 01", timeout_s=0.3):
                pass
        holder.send_signal(signal.SIGKILL)
        holder.wait(10)
        with file_lock(lock, wait=True, what="run of 01", timeout_s=5):
            pass

_CHILD = """
import os, sys, time
from graspsr_lib.common.lifeline import exit_with_parent
exit_with_parent(interval_s=0.1)
print(os.getpid(), flush=True)
time.sleep(60)
"""

_PARENT = f"""
import subprocess, sys, time
child = subprocess.Popen([sys.executable, "-c", {_CHILD!r}], stdout=subprocess.PIPE, text=True)
print(child.stdout.readline().strip(), flush=True)
time.sleep(60)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    status = Path(f"/proc/{pid}/status")
    return not (status.is_file() and "State:\tZ" in status.read_text())


def test_child_exits_when_parent_is_sigkilled():
    parent = subprocess.Popen([sys.executable, "-c", _PARENT], stdout=subprocess.PIPE, text=True)
    child_pid = int(parent.stdout.readline().strip())
    assert _alive(child_pid)
    parent.send_signal(signal.SIGKILL)
    parent.wait(10)
    deadline = time.monotonic() + 10
    while _alive(child_pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(child_pid)
