"""Worker processes that end with the process that started them, however it ends.

Both process pools (the search's :class:`~autospec.pool.EdgePool` and the sweep's trial
workers) call :func:`init_worker` first thing in every worker: it ends the worker with its
parent (:func:`end_with_parent`) and gives it one torch thread. On Linux the kernel sends
the worker ``SIGKILL`` when its parent dies (``prctl(PR_SET_PDEATHSIG)``), on ``SIGKILL`` of
the parent too; elsewhere a daemon thread polls the parent's pid every second.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time

__all__ = ["init_worker", "quiet_single_thread", "end_with_parent", "parent_token"]

_PR_SET_PDEATHSIG = 1


def parent_token() -> tuple[int, bool]:
    """What a pool passes to its workers' initializer, taken in the process (and thread) that
    creates the pool: its pid, and whether the parent-death signal can be used. Linux sends
    that signal when the creating *thread* ends, so only a pool made by the main thread (which
    ends with the process) uses it; others poll."""
    return os.getpid(), threading.current_thread() is threading.main_thread()


def _death_signal() -> bool:
    """Ask the kernel for SIGKILL when the parent dies; False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _poll_parent(parent: int, every_s: float) -> None:
    while True:
        time.sleep(every_s)
        if os.getppid() != parent:
            os._exit(1)


def end_with_parent(token: tuple[int, bool], every_s: float = 1.0) -> None:
    """Make this worker die when the process that :func:`parent_token` describes dies (a
    killed driver must not leave workers computing and writing for nobody)."""
    parent, signal_ok = token
    armed = signal_ok and _death_signal()
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)
    if not armed:
        threading.Thread(target=_poll_parent, args=(parent, every_s), daemon=True).start()


def init_worker(parent: tuple[int, bool]) -> None:
    """What every pool worker does first: end with its parent (``parent``:
    :func:`parent_token`), then :func:`quiet_single_thread`."""
    end_with_parent(parent)
    quiet_single_thread()


def quiet_single_thread() -> None:
    """Use one torch thread (the pool supplies the parallelism) and keep torchrl's INFO lines,
    which would drown the progress, quiet."""
    import torch

    from autospec.progress import set_console_level

    set_console_level(verbose=False)  # before the worker imports torchrl
    torch.set_num_threads(1)
    with contextlib.suppress(RuntimeError):  # already set, or work has started (a fork)
        torch.set_num_interop_threads(1)
