"""``hil.core.forked``: a child runs the target in this process's memory and ends with its status."""

import os
import signal
import subprocess
import sys
import time

import pytest

from hil.core.forked import Forked, can_fork

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="no os.fork here")


def test_the_child_ends_with_the_targets_status_and_sees_the_parents_data(tmp_path):
    marker = tmp_path / "child.txt"
    data = {"made before the fork": 41}

    def target():
        marker.write_text(str(data["made before the fork"] + 1))
        return 3

    child = Forked(target)
    assert child.wait(30) == 3 and child.poll() == 3
    assert marker.read_text() == "42" and child.pid != os.getpid()


def test_a_raising_target_exits_1_and_sys_exit_gives_its_code(capfd):
    def boom():
        raise RuntimeError("kaputt")

    assert Forked(boom).wait(30) == 1
    assert "RuntimeError: kaputt" in capfd.readouterr().err
    assert Forked(lambda: sys.exit(5)).wait(30) == 5
    assert Forked(lambda: sys.exit()).wait(30) == 0


def test_the_child_never_returns_into_the_parents_code(tmp_path):
    """The code after the fork (a ``finally`` here) runs once: in the parent."""
    after = tmp_path / "after"
    try:
        child = Forked(lambda: 0)
    finally:
        with open(after, "a") as out:
            out.write(f"{os.getpid()}\n")
    assert child.wait(30) == 0
    assert after.read_text().split() == [str(os.getpid())]


def test_wait_times_out_and_terminate_ends_the_child():
    # a fork inherits the parent's handlers: an in-process node test earlier in the run may have left StopFlag's
    previous = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        child = Forked(lambda: time.sleep(60) or 0)
    finally:
        signal.signal(signal.SIGTERM, previous)
    with pytest.raises(subprocess.TimeoutExpired):
        child.wait(0.05)
    assert child.poll() is None
    child.terminate()
    assert child.wait(30) == -signal.SIGTERM
    child.kill()  # ended already: nothing happens


def test_forking_is_refused_while_threads_run():
    import threading

    assert can_fork()
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait)
    thread.start()
    try:
        assert not can_fork()
    finally:
        stop.set()
        thread.join()
