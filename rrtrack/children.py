"""Child processes that never outlive rrtrack.

A decoder process (`io.prefetch.prefetch_process`) or a Rerun web server (`sinks.rerun`) started
by a run must end with it however the run ends -- a clean exit, Ctrl-C, SIGTERM, or `kill -9`,
which runs no cleanup at all. On Linux the kernel does it: `die_with_parent()` asks for
SIGTERM when the parent thread dies (prctl PR_SET_PDEATHSIG), and checks that the parent is not
already gone (the race between fork and the prctl call). Elsewhere it does nothing, and the
normal cleanup paths (`finally`, `terminate()`) are all there is.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int | None = None) -> bool:
    """In a child process: have the kernel send SIGTERM when the parent dies. True when armed.

    Args:
        parent_pid: the expected parent (taken before the fork); when the child's parent is
            already another process, the parent is gone and the child ends at once.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if parent_pid is not None and os.getppid() != parent_pid:  # the parent died before the prctl
        os.kill(os.getpid(), signal.SIGTERM)
    return True
