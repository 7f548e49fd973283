"""Parent watch: a process that must not outlive the process that started it.

A process group does not pass a SIGKILL on, and ``PR_SET_PDEATHSIG`` follows the parent *thread*
(which may end before the parent process does), so the library watches instead: a daemon thread polls
the parent pid and ends the process (``os._exit``) once the parent is gone. The notebook kernel starts
it (its parent is the ``graspsr`` runner) and so does every rendering worker (its parent is the kernel),
so killing the runner, even by SIGKILL, ends the whole tree within a few poll intervals.
"""
from __future__ import annotations

import os
import threading

POLL_INTERVAL_S = 0.5
#: Exit status of a process ended by its parent watch.
ORPHAN_EXIT_STATUS = 70

_started: set[int] = set()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def exit_with_parent(parent_pid: int | None = None, interval_s: float = POLL_INTERVAL_S) -> None:
    """End this process when ``parent_pid`` (default: the current parent) dies; idempotent per process.

    Without ``parent_pid`` the check is that this process was re-parented (``os.getppid()`` changed);
    with it, that ``parent_pid`` no longer exists. Does nothing when the parent is pid 1 (a process
    started by init is not watched).
    """
    original = os.getppid()
    watched = original if parent_pid is None else int(parent_pid)
    if watched <= 1 or os.getpid() in _started:
        return
    _started.add(os.getpid())

    def gone() -> bool:
        if parent_pid is None:
            return os.getppid() != original
        return not _alive(watched)

    def watch() -> None:
        event = threading.Event()
        while not event.wait(interval_s):
            if gone():
                os._exit(ORPHAN_EXIT_STATUS)

    threading.Thread(target=watch, name="graspsr-parent-watch", daemon=True).start()
