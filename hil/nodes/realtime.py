"""Real-time process setup of the HIL nodes, as a drive's HIL rig would do it.

``enter_realtime(priority)`` puts the calling thread under ``SCHED_FIFO`` at ``priority``
(1..99) and freezes the garbage collector: every object alive at that point (modules, the
cantools database, the controller's tables; ~105k objects) moves to the permanent generation
and gen-2 collections are switched off, so a full collection over that heap cannot land inside
a sample. Gen-0/1 collections of the short-lived frames stay on.

A real-time node also holds the kernel's CPU-latency request at 0 µs (``hold_cpu_latency``: PM QoS through
``/dev/cpu_dma_latency``, held as long as the process lives), so no CPU enters an idle state slower to leave than a
busy poll. On a virtual machine whose idle CPU halts (the 2-core development host is a Firecracker guest with the
``haltpoll`` cpuidle driver and ``guest_halt_poll_ns=0``: every idle is a VM exit, and the CPU runs again only when
the hypervisor schedules it back in) a node's timer or frame then finds its CPU polling: with idle time on the host
a SCHED_FIFO sleeper's wake-up took half as long with the bound (p99 60-92 against 157-220 µs) and the main job's
round trip p50 0.62 against 0.77 ms; a loaded host has no idle CPU and gains nothing (``docs/protocol.md``, "Third
round"). An idle CPU then polls in the kernel for the run; a process that may not open the device (not root) runs
without it, as before (``RealtimeState.cpu_latency_reason``).

A ``SCHED_FIFO`` node preempts every ordinary process the moment its frame or timer arrives;
under ``SCHED_OTHER`` a wake-up waits behind whatever else runs on that CPU. Only the main
thread is raised (numpy's BLAS threads stay ordinary: spinning FIFO worker threads can starve
it). When the process may not raise its policy (no ``CAP_SYS_NICE`` / ``RLIMIT_RTPRIO``, or no
``sched_setscheduler`` on this OS) the node warns once on stderr and keeps running as before,
so unprivileged runs need nothing. The kernel's RT throttling (``kernel.sched_rt_runtime_us``,
95 % by default) leaves the rest of the machine some CPU should a node spin.

The node CLIs take ``--rt-priority auto|off|N`` (``add_realtime_arguments``; its default comes
from ``$FLEXLINK_RT_PRIORITY``, which the orchestrator passes on, else ``auto``). ``auto`` asks
for ``DEFAULT_PRIORITY[node]`` in real-time runs only: lock-step has no deadline, and FIFO
nodes there measured no faster (the UDS broker and the tap stay ordinary processes and end up
waiting behind them). The controller sits one level above the plant, so on one CPU (the vcan
VM) a sensor frame preempts the plant at once and the torque answer does not wait for the
plant's truth frames or its spin before the next deadline.
"""

from __future__ import annotations

import argparse
import gc
import os
import struct
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass

AUTO, OFF = "auto", "off"
RT_PRIORITY_ENV = "FLEXLINK_RT_PRIORITY"
"""Environment variable with the default of ``--rt-priority`` (the orchestrator passes its environment on)."""
DEFAULT_PRIORITY = {"plant": 40, "controller": 41, "broker": 42}
"""SCHED_FIFO priorities ``auto`` asks for: below the kernel's threaded IRQ handlers (50), so
interrupts are still served while a node spins, and far below the migration/watchdog threads (99).
The UDS broker (raised by the orchestrator, ``raise_process``) sits above both nodes: every
frame between them passes through it, and it only forwards."""
PRIORITY_RANGE = (1, 99)
GEN2_OFF_THRESHOLD = 2**31 - 1
"""A gen-2 threshold no run reaches: full collections never start on their own."""
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
"""The PM QoS CPU-latency device: a 32-bit latency bound [µs] written to it holds while the file stays open."""
_cpu_latency_fd: list[int] = []
"""The open ``CPU_LATENCY_DEVICE`` of this process (``hold_cpu_latency``; closed by the kernel at exit)."""


@dataclass(frozen=True)
class RealtimeState:
    """What ``enter_realtime`` achieved: policy name, FIFO priority (0 under SCHED_OTHER), objects frozen.

    ``reason`` says why real-time scheduling is off (``None`` when it is on or was not asked for);
    ``cpu_latency_us`` the CPU-latency bound held [µs] (None: none), ``cpu_latency_reason`` why not.
    """

    policy: str
    priority: int
    gc_frozen: int
    reason: str | None = None
    cpu_latency_us: int | None = None
    cpu_latency_reason: str | None = None

    def as_dict(self) -> dict[str, object]:
        """The state as a JSON-ready dict (for the node reports)."""
        return asdict(self)


def add_realtime_arguments(parser: argparse.ArgumentParser) -> None:
    """``--rt-priority`` of the node CLIs (default from ``$FLEXLINK_RT_PRIORITY``, else ``auto``)."""
    parser.add_argument("--rt-priority", type=parse_rt_priority, default=os.environ.get(RT_PRIORITY_ENV, AUTO),
                        metavar="auto|off|N",
                        help="SCHED_FIFO priority 1..99; auto (default): the node's default priority in "
                             "real-time runs when permitted (else a warning and the normal scheduler), "
                             f"none in lock-step; off: never. Default from ${RT_PRIORITY_ENV}")


def realtime_from_args(args: argparse.Namespace, node: str, timing: str) -> RealtimeState:
    """``enter_realtime`` as ``--rt-priority`` asks for ``node`` (plant/controller) in a ``timing`` run."""
    return enter_realtime(resolve_priority(args.rt_priority, node, timing))


def parse_rt_priority(text: str) -> int | str:
    """``--rt-priority`` value: ``auto``, ``off`` or a SCHED_FIFO priority 1..99 (``ValueError`` otherwise)."""
    if text in (AUTO, OFF):
        return text
    priority = int(text)
    low, high = PRIORITY_RANGE
    if not low <= priority <= high:
        raise ValueError(f"rt priority {priority} is out of range; allowed {low}..{high}, auto or off")
    return priority


def resolve_priority(option: int | str, node: str, timing: str) -> int | None:
    """The SCHED_FIFO priority to ask for (None: none).

    ``auto`` gives ``DEFAULT_PRIORITY[node]`` in a ``realtime`` run and None in ``lockstep``,
    which has no deadlines to meet.
    """
    if option == OFF or (option == AUTO and timing != "realtime"):
        return None
    return DEFAULT_PRIORITY[node] if option == AUTO else int(option)


def enter_realtime(priority: int | None, warn: Callable[[str], None] | None = None) -> RealtimeState:
    """SCHED_FIFO at ``priority`` for the calling thread and the CPU-latency bound of 0 µs (``hold_cpu_latency``;
    priority None: neither), then freeze the GC.

    Never raises for missing privileges: ``warn`` (default: one line on stderr) is called once
    with the reason and the process keeps its policy; a CPU-latency bound refused is only reported.
    """
    reason = latency_reason = None
    latency_us = None
    if priority is not None:
        reason = _set_fifo(priority)
        if reason is not None:
            (warn or _warn_stderr)(f"real-time scheduling off ({reason}); running under the normal scheduler")
        latency_reason = hold_cpu_latency(0)
        latency_us = None if latency_reason is not None else 0
    frozen = freeze_gc()
    policy, current = _current_policy()
    return RealtimeState(policy, current, frozen, reason, latency_us, latency_reason)


def hold_cpu_latency(latency_us: int, device: str = CPU_LATENCY_DEVICE) -> str | None:
    """Ask the kernel to keep every CPU's wake-up latency within ``latency_us`` [µs] for as long as this process
    lives (PM QoS: ``device`` opened, the bound written as a native 32-bit integer, the file kept open); the reason it
    failed, or None. A second call replaces the bound."""
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as err:
        return f"{device}: {err.strerror}"
    try:
        os.write(fd, struct.pack("=i", latency_us))
    except OSError as err:
        os.close(fd)
        return f"{device}: {err.strerror}"
    while _cpu_latency_fd:
        os.close(_cpu_latency_fd.pop())
    _cpu_latency_fd.append(fd)
    return None


def freeze_gc() -> int:
    """Collect once, move every live object to the permanent generation, stop gen-2 collections.

    Returns the number of frozen objects.
    """
    gc.collect()
    gc.freeze()
    threshold0, threshold1, _ = gc.get_threshold()
    gc.set_threshold(threshold0, threshold1, GEN2_OFF_THRESHOLD)
    return gc.get_freeze_count()


def raise_process(pid: int, priority: int) -> str | None:
    """Put process ``pid`` (e.g. the UDS broker) under SCHED_FIFO ``priority``; the reason it failed, or None."""
    return _set_fifo(priority, pid)


def _set_fifo(priority: int, pid: int = 0) -> str | None:
    """Switch ``pid`` (0: this process) to SCHED_FIFO; the reason it failed, or None."""
    if not hasattr(os, "sched_setscheduler"):
        return "os.sched_setscheduler is not available here"
    try:
        # SCHED_RESET_ON_FORK: processes this node starts (compilers, helpers) run on the normal scheduler
        os.sched_setscheduler(pid, os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0), os.sched_param(priority))
    except PermissionError as err:
        return f"SCHED_FIFO {priority} not permitted: {err.strerror}"
    except OSError as err:
        return f"SCHED_FIFO {priority} refused: {err.strerror}"
    return None


def _current_policy() -> tuple[str, int]:
    """(policy name, FIFO priority) of this process."""
    if not hasattr(os, "sched_getscheduler"):
        return "unknown", 0
    if os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0) == os.SCHED_FIFO:
        return "SCHED_FIFO", os.sched_getparam(0).sched_priority
    return "SCHED_OTHER", 0


def _warn_stderr(text: str) -> None:
    print(f"flexlink: warning: {text}", file=sys.stderr, flush=True)
