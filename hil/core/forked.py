"""Work in a child forked from this process: its imports and data already there, nothing re-imported.

``Forked(target)`` forks; the child runs ``target()`` and ends with its return value as exit status
(1 and the traceback on stderr when it raises, SystemExit's code when it exits), never returning into
the parent's code (``os._exit``: no ``finally``, ``atexit`` or buffered output of the parent runs twice).
The parent gets what it uses of ``subprocess.Popen``: ``pid``, ``poll``, ``wait``, ``terminate``, ``kill``;
``wait`` blocks on the child's end (``waitpid``, or its pidfd with a timeout), it does not poll.

``can_fork()``: only where ``os.fork`` exists and this process runs one thread (a thread holding a lock
at the fork would leave it held in the child).
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable

WAIT_POLL_S = 0.005
"""How often ``wait`` with a timeout looks whether the child ended where there is no pidfd (not Linux >= 5.3) [s]."""
EX_SOFTWARE = 70
"""The child's exit status when ``target`` neither returned nor raised (e.g. a ``BaseException`` in the handler)."""


def can_fork() -> bool:
    """True where ``Forked`` is safe: ``os.fork`` exists and this process runs a single thread."""
    return hasattr(os, "fork") and threading.active_count() == 1


class Forked:
    """A child process forked to run ``target`` (see the module docstring)."""

    def __init__(self, target: Callable[[], int]) -> None:
        sys.stdout.flush()  # what the parent printed must not be printed again by the child
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:
            code = EX_SOFTWARE
            try:
                code = _child(target)
            finally:
                os._exit(code)
        self.pid = pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        """The exit status (negative: the signal that ended it), or None while it runs."""
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        """The exit status once it ended; ``subprocess.TimeoutExpired`` after ``timeout`` [s]. Returns as the child
        ends (a blocking ``waitpid``; with a timeout, the child's pidfd becoming readable), not at a polling tick."""
        if self.returncode is None and timeout is None:
            _, status = os.waitpid(self.pid, 0)
            self.returncode = os.waitstatus_to_exitcode(status)
        elif self.poll() is None:
            self._wait_until(time.monotonic() + timeout)
            if self.poll() is None:
                raise subprocess.TimeoutExpired(f"forked child {self.pid}", timeout)
        return self.returncode

    def _wait_until(self, deadline: float) -> None:
        """Block until the child ended or ``deadline`` (``time.monotonic``) passed."""
        try:
            pidfd = os.pidfd_open(self.pid)
        except (AttributeError, OSError):  # no pidfd here: look every WAIT_POLL_S
            while self.poll() is None and time.monotonic() < deadline:
                time.sleep(WAIT_POLL_S)
            return
        try:
            select.select([pidfd], [], [], max(0.0, deadline - time.monotonic()))
        finally:
            os.close(pidfd)

    def terminate(self) -> None:
        """SIGTERM (nothing once it ended)."""
        self._signal(signal.SIGTERM)

    def kill(self) -> None:
        """SIGKILL (nothing once it ended)."""
        self._signal(signal.SIGKILL)

    def _signal(self, signum: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, signum)


def _child(target: Callable[[], int]) -> int:
    """``target()``'s exit status in the child, its output flushed."""
    try:
        return int(target())
    except SystemExit as done:
        return done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
    except BaseException:  # noqa: BLE001 - the child's traceback goes to its stderr, as a fresh interpreter's would
        traceback.print_exc()
        return 1
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
