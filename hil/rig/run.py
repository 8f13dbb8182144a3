"""The HIL orchestrator: plant and controller as separate processes on one CAN bus, one MCAP.

``run_hil(scenario, bus, out_dir)``:

1. resolves the bus (a ``BusSpec`` or a channel name; ``auto``: ``vcan0`` if it opens, else a UDS
   broker under a temp dir; ``uds:PATH`` starts a broker there unless one answers; interfaces that
   cannot carry several processes are refused) and writes the resolved scenario to
   ``out_dir/scenario.json`` for the nodes;
2. opens its own bus (the tap), starts ``python -m hil controller`` and ``python -m hil plant``
   (stdout/stderr in ``out_dir/*.log``), sends ModeCommand enable once both nodes'
   heartbeats show up (after the scenario's ``before_enable`` parameter commands, each
   answered by a ParamAck); the plant starts sampling when the controller reports RUN;
   at a timed command's sample the host disables, sends the due commands one ParamAck at a
   time and enables again (``hil.rig.host.Host``; writes are accepted only in INIT/READY);
3. logs every frame on the bus to ``out_dir/run.mcap`` while the plant runs (``/can/frames``;
   frames the orchestrator sends are ``tx``: the host sends on a bus connection of its own
   (filtered to the ModeCommand id, so only another host's frames could wake it) and the tap,
   the one connection without receive filters, logs them when they come back, at their place
   in the bus order, which is the order the controller received them in), and decodes them onto
   ``/can/<Message>``, a block of frames at a time (``hil.rig.tap.TapLog``, ``hil.logs.block_log``: at
   most ``BLOCK_FRAMES`` or ``BLOCK_S``; on the UDS bus the wire records as received, ``_RecordTap``;
   frame by frame in slices of at most ``DECODE_SLICE_S`` for a ``--live`` log; the tap runs on the
   normal scheduler below the real-time nodes, and the host following the bus through it reacts within
   a few ms), and every ``STEPS_BATCH_S`` the plant's per-sample truth on
   ``/plant/truth`` and timing on ``/timing``, read from the step log the plant streams beside its
   report (``hil.nodes.step_log``); a killed orchestrator leaves all but its last batch. When the
   plant process ends, it SIGTERMs the controller, logs the plant's last samples and reads both
   nodes' reports: metadata ``run_config`` (plant config, controller kind and full
   ``ControllerConfig``, timing mode, scenario) and ``summary``;
4. scores the run (``hil.core.metrics.run_metrics`` on plant truth) against the scenario's pass
   criteria; every parameter command must be answered *accepted* (summary ``parameters``).

The SecOC key (``docs/security.md``): ``key_file`` (``--key-file``) is handed to both nodes by
path (``--key-file``; the key itself never travels on a command line, in the scenario file, the
logs or the MCAP); without one the run makes an ephemeral key (``ephemeral_key``) in a 0700
directory of its own, removed when the run ends. The summary says which (``key``).

A Ctrl-C of the orchestrator ends the tap loop: the nodes are stopped, the summary (``interrupted``)
and the MCAP are finalised as for a finished run, and ``RunResult.interrupted`` is set. A SIGTERM
stops the nodes and finalises the MCAP. The nodes and the broker are started with a lifeline
(``hil.can.transport.lifeline``): they die with the orchestrator even when it is SIGKILLed.
A channel that cannot be opened is a ``BusError`` before any node starts.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import io
import json
import os
import runpy
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from datetime import datetime
from pathlib import Path
from typing import Any, BinaryIO

import can

from hil.can.protocol import Decoder, receive_filters
from hil.can.secoc import load_key, write_key_file
from hil.can.transport import BusSpec, open_bus, resolve_auto, resolve_bus_spec, transport_name
from hil.can.transport.broker import Broker
from hil.can.transport.bus_spec import check_multi_process
from hil.can.transport.lifeline import spawn, tie_to_parent
from hil.can.transport.wire import unpack
from hil.core.configure import controller_config_for
from hil.core.controllers import fixed_step_kind
from hil.core.errors import BusError
from hil.core.forked import Forked, can_fork
from hil.core.jsonvalue import to_json_value
from hil.core.plant import Plant
from hil.core.settings import verdict_basis
from hil.logs.digest import LiveDigest, RunDigest
from hil.logs.mcap_log import RunLog, sigterm_as_exit
from hil.logs.sim_log import log_plant_changes
from hil.nodes.realtime import AUTO, RT_PRIORITY_ENV, parse_rt_priority, raise_process, resolve_priority
from hil.nodes.step_log import step_log_path
from hil.rig.host import Host
from hil.rig.live import PROGRESS_INTERVAL_S, LiveStatus
from hil.rig.live_server import LiveRunLog, LiveServer
from hil.rig.scenario import Scenario
from hil.rig.summary import summarise
from hil.rig.tap import TapLog, enlarge_receive_buffer

START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0
REALTIME_SLACK_S = 30.0
LOCKSTEP_WALL_PER_SIM = 10.0
STEPS_BATCH_S = 1.0
"""The tap reads the plant's new samples every this many seconds: a killed run keeps all but its last batch."""
STEP_SLICE_ROWS = 8
"""Plant samples the tap logs at a time between frames (about 1 ms of JSON)."""
DECODE_SLICE_S = 0.002
"""The longest the tap decodes at a time between frames: the host reacts to the bus within about this."""
RECEIVE_BURST_FRAMES = 64
"""Frames the tap takes off the bus at most before it decodes (each is logged and handed to the host at once)."""
RECORD_ID = struct.Struct("<I")
"""A wire record's arbitration id (at byte 8)."""
PROCESS_CHECK_S = 0.005
"""The tap looks whether a node process ended this often (not per frame: each look is a system call)."""
WIND_DOWN_QUIET_S = 0.1
"""After both nodes ended, a wind-down whose frame count does not add up ends once the bus was quiet this long [s]."""
WIND_DOWN_MAX_S = 1.5
"""The longest the run's wind-down follows the bus after the plant's last sample [s]."""


@dataclasses.dataclass
class RunResult:
    """A finished (or interrupted) run: the summary dict, whether it passed, the MCAP path."""

    summary: dict[str, Any]
    passed: bool
    mcap: Path
    interrupted: bool = False
    digest: RunDigest | None = None
    """What a report needs of the MCAP, gathered while it was written (``hil.logs.digest.LiveDigest``; None: read it)."""


def run_hil(scenario: Scenario, bus: str | BusSpec = "auto", out_dir: Path | None = None,
            on_progress: Callable[[LiveStatus], None] | None = None, key_file: Path | None = None,
            live: LiveServer | None = None, on_plant_end: Callable[[RunDigest], None] | None = None,
            fixed_step: str = "auto") -> RunResult:
    """Run ``scenario`` as a HIL test on ``bus`` (a ``BusSpec`` or a channel name; see the module docstring).

    A bus option that names no usable bus is a ``ValueError``; a bus that does not open a ``BusError``.
    on_progress: called with the tap's ``LiveStatus`` about every ``PROGRESS_INTERVAL_S``.
    key_file: the deployment's SecOC key (``flexlink keygen``); None: a key of this run only (``ephemeral_key``).
    live: also serve the log's topics on this Foxglove WebSocket server while the run goes on (closed with the log).
    on_plant_end: called once the plant process ended by itself (not on Ctrl-C) and the host's end-of-run
        ModeCommand is answered, with the log's digest so far (``LiveDigest.so_far``: every plant sample logged, the
        last frames still coming, no summary yet), before the controller is stopped: ``hil run`` hands its figures
        to be drawn then.
    fixed_step: how the controller node runs a ``fixed`` controller's step (``hil.core.controllers.FIXED_STEPS``;
        ``auto``: the compiled C in lock-step when it builds, else the Python model with a one-line notice on
        stderr); the summary's ``controller_step`` says which ran (``c``, ``python``, ``pil``).
    """
    spec = resolve_bus_spec(channel=bus) if isinstance(bus, str) else bus
    check_multi_process(spec, "hil run")
    out_dir = Path(out_dir) if out_dir is not None else default_out_dir(scenario.name)
    run_config = run_config_of(scenario)
    step = controller_step(scenario, fixed_step)
    out_dir.mkdir(parents=True, exist_ok=True)
    with ExitStack() as stack:
        key_source = "file" if key_file is not None else "ephemeral"
        key_file = key_file if key_file is not None else stack.enter_context(ephemeral_key())
        key = load_key(key_file)
        try:
            spec = resolve_auto(spec, stack, on_broker=lambda broker: raise_broker(broker.process.pid, scenario.timing),
                                launch_broker=fork_broker if _forking() else None)
        except can.CanError as err:
            raise BusError(str(err)) from err
        transport = transport_name(spec)
        tap = _open(spec)
        stack.callback(tap.shutdown)
        enlarge_receive_buffer(tap)
        host_bus = _open(spec, receive_filters(("ModeCommand",), scenario.node_id))
        stack.callback(host_bus.shutdown)
        scenario_path = out_dir / "scenario.json"
        scenario_path.write_text(json.dumps(scenario.data, indent=1))
        mcap_path = out_dir / "run.mcap"
        log = stack.enter_context(RunLog(mcap_path) if live is None else LiveRunLog(mcap_path, live))
        decoder = Decoder(scenario.node_id)
        log.observer = digest = LiveDigest(log, decoder)
        stack.enter_context(sigterm_as_exit())
        log.add_metadata("run_config", run_config | {"transport": transport, "interface": spec.interface,
                                                     "channel": spec.channel, "bitrate": spec.bitrate})
        # what is set up stays out of the collector's full passes (one took 40 ms mid-run, beyond a host reaction), here
        # and in the nodes forked with it; frozen without a collection first: a full pass over it costs 0.1-0.3 s
        gc.freeze()
        nodes = _Nodes(spec, scenario_path, out_dir, key_file, step)
        stack.callback(nodes.stop)
        frames = TapLog(log, decoder, step_log_path(nodes.reports["plant"]), blocks=True)
        gc.freeze()

        def plant_ended() -> None:
            frames.decode_all()  # the plant's last samples (its step log is complete: the process ended)
            if on_plant_end is not None and (so_far := digest.so_far()) is not None:
                on_plant_end(so_far)

        tap_stats = _tap(frames, tap, Host.for_scenario(scenario, host_bus, key), nodes, on_progress, plant_ended)
        nodes.stop()
        frames.decode_all()  # the plant's last samples
        log_plant_changes(log, (nodes.report("plant") or {}).get("plant_changes", []), 0)
        summary = summarise(scenario, transport, nodes, tap_stats)
        summary["key"] = key_source
        summary["controller_step"] = (nodes.report("controller") or {}).get("step")
        summary["mcap"] = str(log.path)
        log.add_metadata("summary", {k: v for k, v in summary.items() if k != "mcap"})
    return RunResult(summary, bool(summary["passed"]), out_dir / "run.mcap", tap_stats["interrupted"], digest.digest())


def default_out_dir(name: str) -> Path:
    """``runs/<YYYYmmdd-HHMMSS>-<name>`` under the current directory."""
    return Path("runs") / f"{datetime.now():%Y%m%d-%H%M%S}-{name}"


def _open(spec: BusSpec, can_filters: list[dict] | None = None) -> can.BusABC:
    try:
        return open_bus(spec, can_filters=can_filters)
    except can.CanError as err:
        raise BusError(str(err)) from err


def raise_broker(pid: int, timing: str) -> None:
    """SCHED_FIFO for the UDS broker process ``pid`` in a ``timing`` run as ``$FLEXLINK_RT_PRIORITY`` says."""
    option = parse_rt_priority(os.environ.get(RT_PRIORITY_ENV, AUTO))
    priority = resolve_priority(option, "broker", timing)
    if priority is not None and (reason := raise_process(pid, priority)) is not None:
        print(f"flexlink: warning: UDS broker stays under the normal scheduler ({reason})", file=sys.stderr)


@contextmanager
def ephemeral_key() -> Iterator[Path]:
    """A fresh key in a file of its own (mode 0600) in a new directory (mode 0700), both removed afterwards.

    What ``hil run`` uses without ``--key-file``: the host and the two nodes of this run share a key no
    earlier recording was made with, so nothing recorded before can be replayed into it.
    """
    directory = Path(tempfile.mkdtemp(prefix="flexlink-key-"))  # mkdtemp: mode 0700
    try:
        yield write_key_file(directory / "secoc.key")
    finally:
        shutil.rmtree(directory, ignore_errors=True)


def controller_step(scenario: Scenario, fixed_step: str) -> str:
    """The controller node's ``--fixed-step`` (``c`` or ``python``) for ``fixed_step`` (``auto`` resolved here, once:
    ``hil.core.controllers.fixed_step_kind``, which builds the C step; a fall-back is one line on stderr)."""
    settings = scenario.settings
    config = controller_config_for(Plant(settings.plant), **settings.controller_settings)
    kind, notice = fixed_step_kind(settings.controller, scenario.timing, fixed_step, config)
    if notice is not None:
        print(f"flexlink: note: {notice}", file=sys.stderr)
    return "c" if kind == "c" else "python"


class _Nodes:
    """The plant and controller processes of one run (forked or spawned: ``start_node``); ``fixed_step``: the
    controller's ``--fixed-step``."""

    def __init__(self, spec: BusSpec, scenario_path: Path, out_dir: Path, key_file: Path, fixed_step: str) -> None:
        self.reports = {name: out_dir / f"{name}.json" for name in ("plant", "controller")}
        self.processes: dict[str, subprocess.Popen[bytes] | Forked] = {}
        step_log_path(self.reports["plant"]).unlink(missing_ok=True)  # the tap must not read an earlier run's
        for name in ("controller", "plant"):
            self.reports[name].unlink(missing_ok=True)
            with open(out_dir / f"{name}.log", "wb") as output:
                step = ["--fixed-step", fixed_step] if name == "controller" else []
                self.processes[name] = start_node([name, *spec.cli_args(), "--scenario", str(scenario_path),
                                                   "--report", str(self.reports[name]), "--key-file", str(key_file),
                                                   *step], output)

    def terminate(self) -> None:
        """SIGTERM every node still running (the plant first), without waiting."""
        for name in ("plant", "controller"):
            self.processes[name].terminate()

    def ended(self) -> bool:
        """True once both node processes ended."""
        return all(process.poll() is not None for process in self.processes.values())

    def frames_sent(self) -> int | None:
        """The frames both nodes sent (their reports' ``send_path``), None while a report lacks the count."""
        counts = [((self.report(name) or {}).get("send_path") or {}).get("sent") for name in self.processes]
        return None if None in counts else sum(counts)

    def stop(self) -> None:
        """SIGTERM every node still running (the plant first), SIGKILL after ``STOP_TIMEOUT_S``."""
        for name in ("plant", "controller"):
            process = self.processes[name]
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()

    def exit_codes(self) -> dict[str, int | None]:
        """Each node's exit status (None while running)."""
        return {name: p.poll() for name, p in self.processes.items()}

    def report(self, name: str) -> dict[str, Any] | None:
        """A node's JSON report, or None when it wrote none."""
        path = self.reports[name]
        try:
            return json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return None


SPAWN_NODES_ENV = "FLEXLINK_SPAWN_NODES"
"""Set (to anything but empty or 0): every node a fresh ``python -m hil NODE`` (e.g. to profile each with cProfile)."""
HIL_MAIN = Path(__file__).parents[1] / "__main__.py"
"""The ``python -m hil`` script a forked node runs."""
NODE_NAME_SUFFIX = "-node"
"""A forked node's process name (``/proc/PID/comm``): ``plant-node``, ``controller-node``."""
BROKER_NAME = "uds-broker"
"""A forked UDS broker's process name (``/proc/PID/comm``)."""


def start_node(argv: list[str], output: BinaryIO) -> subprocess.Popen[bytes] | Forked:
    """``flexlink ARGV`` (``argv[0]`` the node's verb) as a process of its own with a lifeline, stdout and stderr
    to ``output``, unbuffered.

    Forked from this process (``hil.core.forked``) when it runs one thread: the interpreter, numpy, scipy,
    cantools and the DBC are already loaded, so the node is up in a fraction of the second a fresh interpreter
    takes to import them; else (threads, ``$FLEXLINK_SPAWN_NODES``) a fresh interpreter, ``python -m hil ARGV``.
    The node runs the same verb either way. The forked child starts as a fresh interpreter would run it: a
    session of its own with the lifeline (``hil.can.transport.lifeline.tie_to_parent``; process name
    ``<verb>-node``), the default SIGINT and SIGTERM handlers, no profiler, stdout and stderr written through.
    """
    if _forking():
        return Forked(functools.partial(_node_main, argv, output, os.getpid()))
    return spawn([sys.executable, "-m", "hil", *argv], stdout=output, stderr=subprocess.STDOUT,
                 env=os.environ | {"PYTHONUNBUFFERED": "1"})


def _forking() -> bool:
    """Whether this run forks its processes: it runs one thread (``hil.core.forked.can_fork``), no ``$FLEXLINK_SPAWN_NODES``."""
    return can_fork() and os.environ.get(SPAWN_NODES_ENV, "") in ("", "0")


def fork_broker(path: Path) -> Forked:
    """The UDS broker on ``path`` forked from this process (``hil.can.transport.broker.Broker``: no interpreter to
    start, nothing to import), with the lifeline and the process name ``BROKER_NAME``; the heap is frozen first
    (``gc.freeze``: the broker's collections skip what it inherited). SIGTERM and SIGINT end it at once (out of its
    wait for the next frame, which otherwise sees the stop only at its next timeout), its sockets closed and its
    socket file removed."""
    gc.freeze()
    return Forked(functools.partial(_broker_main, path, os.getpid()))


def _broker_main(path: Path, parent_pid: int) -> int:
    _as_fresh_process(parent_pid, BROKER_NAME)
    broker = Broker(path)

    def stop(signum: int, frame: Any) -> None:
        raise SystemExit(0)  # serve_forever's ``finally`` closes the broker

    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, stop)
    broker.serve_forever()
    return 0


def node_role(pid: int) -> str | None:
    """``plant`` or ``controller`` when process ``pid`` is a run's node (forked: its process name; spawned: its
    command line ``python -m hil NODE ...``), else None (also for a process gone; Linux ``/proc``)."""
    try:
        name = Path(f"/proc/{pid}/comm").read_text().strip()
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().decode(errors="replace").split("\0")
    except OSError:
        return None
    for role in ("plant", "controller"):
        if name == role + NODE_NAME_SUFFIX or argv[1:4] == ["-m", "hil", role]:
            return role
    return None


def _node_main(argv: list[str], output: BinaryIO, parent_pid: int) -> int:
    """The forked node's life (see ``start_node``): ``python -m hil ARGV``'s script; its ``sys.exit`` status ends
    the child (``hil.core.forked``)."""
    for fd in (1, 2):
        os.dup2(output.fileno(), fd)
    os.environ["PYTHONUNBUFFERED"] = "1"
    _as_fresh_process(parent_pid, argv[0] + NODE_NAME_SUFFIX)
    sys.argv = [sys.argv[0], *argv]
    runpy.run_path(str(HIL_MAIN), run_name="__main__")  # what ``python -m hil ARGV`` runs: it ends in sys.exit
    return 0


def _as_fresh_process(parent_pid: int, name: str) -> None:
    """A forked child set up as a fresh interpreter would start: the lifeline to ``parent_pid`` and a session of its own
    (``tie_to_parent``; process name ``name``), no profiler, the default SIGINT and SIGTERM handlers, stdout and
    stderr on file descriptors 1 and 2 written through (not whatever object the parent had there: a test runner's
    capture)."""
    tie_to_parent(parent_pid, name)
    sys.setprofile(None)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), write_through=True)
    sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), write_through=True, errors="backslashreplace")


def run_config_of(scenario: Scenario) -> dict[str, Any]:
    """The run_config metadata record of ``scenario``: plant and controller configuration, timing, node id, ..."""
    settings = scenario.settings
    plant = Plant(settings.plant)
    config = controller_config_for(plant, **settings.controller_settings)
    return {
        "scenario": scenario.name,
        "plant_config": to_json_value(dataclasses.asdict(settings.plant)),
        "controller": settings.controller,
        "controller_config": to_json_value(dataclasses.asdict(config)),
        "reference": settings.reference,
        "duration_s": settings.duration_s,
        "timing": scenario.timing,
        "node_id": scenario.node_id,
        "bitrate_bps": scenario.bitrate_bps,
        "link_faults": [dataclasses.asdict(f) for f in scenario.link_faults],
        "verdict_basis": dataclasses.asdict(verdict_basis(plant)),
    }


class _SigintFlag:
    """Ctrl-C (SIGINT) as a flag the tap loop reads between frames, so that it never lands inside an
    MCAP write: a ``KeyboardInterrupt`` raised in the middle of a record left half of it in the
    chunk, and the file's later records could not be parsed (a garbage channel id). Only in the
    main thread, where Python delivers signals; elsewhere SIGINT keeps its own handler."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None

    def __enter__(self) -> _SigintFlag:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._on_sigint)
        return self

    def _on_sigint(self, signum: int, frame: Any) -> None:
        self.requested = True

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def _tap(frames: TapLog, bus: can.BusABC, host: Host, nodes: _Nodes,
         on_progress: Callable[[LiveStatus], None] | None, plant_ended: Callable[[], None]) -> dict[str, Any]:
    """Log every frame until the plant process ends (or Ctrl-C), handing each to the ``host``; ``plant_ended`` is
    called in the wind-down when the plant process ended by itself (``_wind_down``)."""
    scenario = host.scenario
    duration_s = scenario.settings.duration_s
    budget_s = START_TIMEOUT_S + (duration_s * LOCKSTEP_WALL_PER_SIM if scenario.timing == "lockstep"
                                  else duration_s + REALTIME_SLACK_S)
    deadline = time.monotonic() + budget_s
    live = LiveStatus(duration_s, scenario.settings.plant.period_s, host.ids["PlantTruthAngles"])
    with _SigintFlag() as sigint:
        try:
            interrupted = _follow(frames, bus, host, nodes, on_progress, live, deadline, sigint, plant_ended)
        finally:
            frames.decode_all()
    return {"counters": frames.decoder.counters.as_dict(), "timed_out": time.monotonic() >= deadline,
            "parameters": host.parameters(), "interrupted": interrupted, "recoveries": host.recoveries,
            "mode_commands": host.mode_commands(), "answered_states": frames.states.changes}


def _follow(frames: TapLog, bus: can.BusABC, host: Host, nodes: _Nodes,
            on_progress: Callable[[LiveStatus], None] | None, live: LiveStatus, deadline: float,
            sigint: _SigintFlag, plant_ended: Callable[[], None]) -> bool:
    """The tap loop until the plant process ends, the wall budget runs out or Ctrl-C (True), then the wind-down
    (``_wind_down``, with ``plant_ended``) unless Ctrl-C."""
    next_report_s = time.monotonic() + PROGRESS_INTERVAL_S
    next_batch_s = time.monotonic() + STEPS_BATCH_S
    next_check_s = 0.0
    records = _RecordTap(frames, bus, host, live) if frames.blocks and hasattr(bus, "recv_record") else None
    while not sigint.requested:
        now_s = time.monotonic()
        if now_s >= next_check_s:  # a waitpid per node: not once per frame
            next_check_s = now_s + PROCESS_CHECK_S
            if nodes.processes["plant"].poll() is not None or nodes.processes["controller"].poll() is not None \
                    or now_s >= deadline:
                break
        host.poll()
        if records is None:
            frame = bus.recv(timeout=0.05)
            received = 0
            while frame is not None:  # every frame already waiting, each handed to the host as it comes
                frames.add(frame, host.direction(frame))
                host.on_frame(frame)
                live.on_frame(frame)
                received += 1
                frame = bus.recv(timeout=0.0) if received < RECEIVE_BURST_FRAMES else None
        else:
            records.receive(0.05)
        frames.decode_pending(DECODE_SLICE_S)
        frames.log_steps(None if frames.blocks else STEP_SLICE_ROWS)
        if time.monotonic() >= next_batch_s:
            next_batch_s = time.monotonic() + STEPS_BATCH_S
            frames.read_new_steps()
        if on_progress is not None and time.monotonic() >= next_report_s:
            next_report_s = time.monotonic() + PROGRESS_INTERVAL_S
            on_progress(live)
    if not sigint.requested:
        _wind_down(frames, bus, host, nodes, plant_ended)
    return sigint.requested


def _wind_down(frames: TapLog, bus: can.BusABC, host: Host, nodes: _Nodes, plant_ended: Callable[[], None]) -> None:
    """The end of a run (the plant ended, or the controller, or the wall budget): the frames still coming logged and
    followed by the host, the nodes stopped.

    Once the host has disabled the controller after the plant's last sample (``Host.stopped``) and that ModeCommand
    is answered — or, without that (a ModeCommand sent again, a run that did not reach its last sample), once no
    ModeCommand awaits its answer (``Host.poll`` resends it) and the bus was quiet for ``WIND_DOWN_QUIET_S`` —
    ``plant_ended`` is called if the plant process ended, and the nodes still running get SIGTERM. Once both ended, the
    wind-down is over when the tap holds every frame the nodes and the host sent (the counts of their reports and of
    the host: nothing of theirs is left in flight), else (another sender on the bus, a report without the count) once
    the bus was quiet for ``WIND_DOWN_QUIET_S``; at most ``WIND_DOWN_MAX_S``.
    """
    end_s = time.monotonic() + WIND_DOWN_MAX_S
    stopping = False
    ended_s = sent = None
    last_frame_s = time.monotonic()
    while (now_s := time.monotonic()) < end_s:
        host.poll()
        if not stopping and not host.awaiting_mode_ack and (
                (host.stopped and not host.mode_counts["retries"]) or now_s - last_frame_s >= WIND_DOWN_QUIET_S):
            if nodes.processes["plant"].poll() is not None:
                plant_ended()
            nodes.terminate()
            stopping = True
        if stopping and ended_s is None and nodes.ended():
            ended_s, sent = now_s, nodes.frames_sent()
        if ended_s is not None and ((sent is not None and frames.own_frames == sent + host.frames_sent)
                                    or now_s - max(ended_s, last_frame_s) >= WIND_DOWN_QUIET_S):
            return
        frame = bus.recv(timeout=PROCESS_CHECK_S)
        if frame is not None:
            last_frame_s = time.monotonic()
            frames.add(frame, host.direction(frame))
            host.on_frame(frame)


class _RecordTap:
    """The tap loop's receive on a bus that hands out wire records (the UDS bus): each record kept as it came
    (``TapLog.add_record``), a ``can.Message`` built only of the frames the host or the progress line follow
    (their ids; any frame while a frame the host sent is on its way back: its ``tx`` direction)."""

    def __init__(self, frames: TapLog, bus: can.BusABC, host: Host, live: LiveStatus) -> None:
        self.frames, self.bus, self.host, self.live = frames, bus, host, live
        self.followed = frozenset(host.ids.values()) | {live.truth_id}

    def receive(self, timeout_s: float) -> None:
        """Every record waiting (at most ``RECEIVE_BURST_FRAMES``), the first within ``timeout_s``."""
        frames, host, live, followed, recv_record = self.frames, self.host, self.live, self.followed, self.bus.recv_record
        record = recv_record(timeout_s)
        received = 0
        while record is not None:
            if host.in_flight or RECORD_ID.unpack_from(record, 8)[0] in followed:
                frame = unpack(record)
                frames.add_record(record, host.direction(frame))
                host.on_frame(frame)
                live.on_frame(frame)
            else:
                frames.add_record(record, "rx")
                live.frames += 1
            received += 1
            record = recv_record(0.0) if received < RECEIVE_BURST_FRAMES else None
