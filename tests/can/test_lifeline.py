"""Children started with a lifeline die with their parent, also when the parent is SIGKILLed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.can.transport.lifeline import spawn

PARENT = """
import sys, time
from hil.can.transport.lifeline import spawn
child = spawn([sys.executable, "-c", "import time; time.sleep(600)"])
print(child.pid, flush=True)
time.sleep(600)
"""


def _alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def _wait_gone(pid: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not _alive(pid):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux only")
@pytest.mark.parametrize("lifeline", [True, False])
def test_a_sigkilled_parent_takes_its_child_along(lifeline):
    """With the lifeline the child is gone within seconds; without it (plain Popen) it outlives the parent."""
    script = PARENT if lifeline else PARENT.replace("spawn([", "subprocess.Popen([").replace(
        "from hil.can.transport.lifeline import spawn", "import subprocess")
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE)
    child_pid = int(parent.stdout.readline())
    assert _alive(child_pid)
    parent.send_signal(signal.SIGKILL)
    parent.wait(10)
    try:
        assert _wait_gone(child_pid, 5.0) is lifeline
    finally:
        if _alive(child_pid):
            os.kill(child_pid, signal.SIGKILL)


def test_a_child_has_its_own_session():
    """A Ctrl-C at the terminal (SIGINT to the foreground group) reaches only the parent."""
    child = spawn([sys.executable, "-c", "import os; print(os.getsid(0))"], stdout=subprocess.PIPE)
    sid = int(child.communicate(timeout=30)[0])
    assert sid == child.pid and sid != os.getsid(0)
