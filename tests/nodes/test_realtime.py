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


def test_the_cpu_latency_bound_is_written_as_a_32_bit_integer_and_held_open(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    assert realtime.hold_cpu_latency(0, str(device)) is None
    held = realtime._cpu_latency_fd[0]
    assert device.read_bytes() == (0).to_bytes(4, sys.byteorder) and os.fstat(held).st_ino == device.stat().st_ino
    assert realtime.hold_cpu_latency(5, str(device)) is None  # a second bound replaces the first: one file held
    assert realtime._cpu_latency_fd != [held] and len(realtime._cpu_latency_fd) == 1
    os.close(realtime._cpu_latency_fd.pop())
    missing = realtime.hold_cpu_latency(0, str(tmp_path / "none"))
    assert missing is not None and "No such file" in missing and not realtime._cpu_latency_fd


@pytest.mark.skipif(not os.access(realtime.CPU_LATENCY_DEVICE, os.W_OK), reason="no writable /dev/cpu_dma_latency")
def test_a_realtime_node_holds_the_kernels_cpu_latency_at_zero_while_it_lives():
    """The kernel's own aggregate (the device read back) is 0 µs while the node lives."""
    state = _in_child("import json, struct; from hil.nodes.realtime import enter_realtime, CPU_LATENCY_DEVICE\n"
                      "s = enter_realtime(12)\n"
                      "held = struct.unpack('=i', open(CPU_LATENCY_DEVICE, 'rb').read(4))[0]\n"
                      "print(json.dumps([s.as_dict(), held]))")
    reported, held = state
    assert reported["cpu_latency_us"] == 0 and reported["cpu_latency_reason"] is None and held == 0


def test_no_priority_asks_for_no_cpu_latency_bound():
    state = _in_child("import json; from hil.nodes.realtime import enter_realtime\n"
                      "print(json.dumps(enter_realtime(None).as_dict()))")
    assert state["cpu_latency_us"] is None and state["cpu_latency_reason"] is None
