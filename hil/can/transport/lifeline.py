"""Child processes that die with the process that started them, however it dies.

``spawn(argv, ...)`` is ``subprocess.Popen`` with a lifeline: in the child, between fork and
exec, Linux ``prctl(PR_SET_PDEATHSIG, SIGTERM)`` asks the kernel to send SIGTERM when the parent
exits — also on a SIGKILL of the parent, which no handler or ``finally`` of the parent sees. If
the parent is already gone by then (the race between fork and prctl) the child exits at once.
The child also gets a session of its own, so a Ctrl-C at the terminal reaches only the parent,
which then stops its children in order (SIGTERM: the nodes write their reports, the broker
removes its socket). Where ``prctl`` is missing (not Linux) only the session is set.

The death signal is tied to the parent *thread* that forked: spawn from the thread that lives
as long as the children should (the orchestrator's main thread).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import subprocess
import sys
from collections.abc import Callable, Sequence
from typing import Any

PR_SET_PDEATHSIG = 1
PR_SET_NAME = 15


def _prctl() -> Callable[..., int] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _prctl()


def _lifeline(parent_pid: int) -> Callable[[], None]:
    def in_child() -> None:
        if _PRCTL is not None:
            _PRCTL(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent_pid:
            os._exit(1)

    return in_child


def tie_to_parent(parent_pid: int, name: str) -> None:
    """In a child forked without exec (``hil.rig.run``'s nodes): ``spawn``'s lifeline to ``parent_pid`` and a session
    of its own; ``name`` becomes the process name (``/proc/PID/comm``, at most 15 bytes), which tells it apart from
    its parent, whose command line it keeps."""
    os.setsid()
    _lifeline(parent_pid)()
    if _PRCTL is not None:
        _PRCTL(PR_SET_NAME, ctypes.c_char_p(name.encode()[:15]), 0, 0, 0)


def spawn(argv: Sequence[str], **popen_kwargs: Any) -> subprocess.Popen[bytes]:
    """``subprocess.Popen(argv, **popen_kwargs)`` whose child gets SIGTERM when this process dies."""
    return subprocess.Popen(list(argv), preexec_fn=_lifeline(os.getpid()), start_new_session=True, **popen_kwargs)
