"""Real-time setup of the node processes: option parsing, the fallback without privileges, the GC freeze.

Scheduling changes run in a child process, so the test process itself never becomes SCHED_FIFO.
"""

import json
import os
import subprocess
import sys

import pytest

from hil.nodes import realtime
from hil.nodes.realtime import DEFAULT_PRIORITY, enter_realtime, parse_rt_priority, resolve_priority


def test_parse_rt_priority_accepts_auto_off_and_1_to_99_only():
    assert parse_rt_priority("auto") == "auto"
    assert parse_rt_priority("off") == "off"
    assert parse_rt_priority("1") == 1 and parse_rt_priority("99") == 99
    for bad in ("0", "100", "high"):
        with pytest.raises(ValueError):
            parse_rt_priority(bad)


def test_auto_asks_for_the_node_default_in_realtime_runs_only():
    assert resolve_priority("auto", "plant", "realtime") == DEFAULT_PRIORITY["plant"]
    assert DEFAULT_PRIORITY["controller"] > DEFAULT_PRIORITY["plant"]
    assert resolve_priority("auto", "controller", "lockstep") is None
    assert resolve_priority(7, "plant", "lockstep") == 7
    assert resolve_priority("off", "plant", "realtime") is None


def test_refused_fifo_warns_once_and_keeps_running(monkeypatch):
    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(realtime, "freeze_gc", lambda: 0)  # keep this process's GC as it is
    warnings = []
    state = enter_realtime(40, warn=warnings.append)
    assert len(warnings) == 1 and "not permitted" in warnings[0]
    assert state.reason is not None and "not permitted" in state.reason
    assert state.policy == "SCHED_OTHER" and state.priority == 0


def _in_child(code):
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def test_freeze_moves_live_objects_to_the_permanent_generation_and_stops_gen2():
    state = _in_child("import gc, json; from hil.nodes.realtime import enter_realtime\n"
                      "s = enter_realtime(None); print(json.dumps([s.as_dict(), gc.get_threshold()[2], "
                      "gc.get_freeze_count()]))")
    reported, gen2_threshold, frozen = state
    assert reported["gc_frozen"] == frozen > 1000
    assert gen2_threshold == realtime.GEN2_OFF_THRESHOLD
    assert reported["reason"] is None


def _fifo_permitted():
    try:
        subprocess.run(["chrt", "-f", "1", "true"], check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError):
        return False
    return True


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler") or not _fifo_permitted(),
                    reason="SCHED_FIFO not permitted here")
def test_fifo_is_set_when_permitted():
    state = _in_child("import json, os; from hil.nodes.realtime import enter_realtime\n"
                      "s = enter_realtime(12); policy = os.sched_getscheduler(0)\n"
                      "import subprocess, sys\n"
                      "child = subprocess.run([sys.executable, '-c', 'import os; print(os.sched_getscheduler(0))'],"
                      " capture_output=True, text=True).stdout\n"
                      "print(json.dumps([s.as_dict(), policy & ~os.SCHED_RESET_ON_FORK == os.SCHED_FIFO,"
                      " os.sched_getparam(0).sched_priority, int(child) == os.SCHED_OTHER]))")
    reported, is_fifo, priority, child_normal = state
    assert is_fifo and priority == 12
    assert child_normal  # SCHED_RESET_ON_FORK: what a node starts does not inherit its real-time policy
    assert reported["policy"] == "SCHED_FIFO" and reported["priority"] == 12
