"""HIL timing benchmark: real-time lateness, round trip and misses under bus load, lock-step speed, 1 kHz.

    python benchmarks/bench_hil.py [--duration-s 60] [--repeat 3] [--rogue-hz 0,1000,2000]
                                   [--fast-period-s 0.001] [--channel auto] [--json]

On ``--channel`` (``auto``: vcan0 where it exists — e.g. inside ``../shared/vcan-vm/run-in-vcan-vm``
— else the UDS broker) it runs:

- ``--repeat`` real-time runs of ``--duration-s`` at the paper's 8 ms (500 kbit/s) for each
  rate of a rogue sender (``hil.rig.rogue``: foreign ids, random payloads; 0 = none);
- ``--repeat`` such runs without the rogue with ``--step-controller`` (default ``c``: the compiled C step a
  drive runs, bit-exact with the Python ``fixed`` model): ``realtime_8ms_rogue_0_c``, the round trip and its
  hops with the controller step a drive would have;
- ``--repeat`` real-time runs at ``--fast-period-s`` (default 1 ms, 1 Mbit/s; 0 skips them; the 1 kHz case alone:
  ``--rogue-hz '' --lockstep-s 0``, printed, not written to ``benchmarks/results``);
- one lock-step ``flexlink hil run --timing lockstep --duration-s <--lockstep-s>`` at 8 ms from the shell
  (a child process, as a user types it): ``lockstep_cli_speedup`` is simulated time over the wall clock
  until the command returns (start-up, run, teardown, report and plots), ``lockstep_run_speedup``
  simulated time over the plant's loop alone (summary ``wall_s``), ``inprocess_speedup`` the same
  scenario's in-process closed loop (``hil.studies.closed_loop``, the ceiling: no processes, no bus),
  and ``lockstep_profile`` the seconds of each stage of that command (``stage_profile``);
  ``lockstep_tap_cpu_s`` the CPU of the tap's logging of that run's frames read back, frame by frame
  and in blocks as ``hil run`` logs them (``tap_cpu_s``: a ratio in one process, less hostage to the load).

The lock-step command runs the ``fixed`` controller with ``--fixed-step`` (default ``auto``: the compiled C step,
bit-exact, where a C compiler builds it; ``python``: the Python model); ``lockstep_controller_step`` says which ran.

``--cprofile DIR`` also runs every process of the lock-step command (orchestrator, broker, both nodes)
under ``cProfile`` (a ``sitecustomize`` on ``PYTHONPATH``; the nodes then fresh interpreters,
``$FLEXLINK_SPAWN_NODES``, not forked): ``DIR/<process>-<pid>.prof`` for ``python -m pstats`` (the
profiler slows every process, and the nodes start as before forking: the speedups of that run are not the figures),
and ``lockstep_node_profile``: per process, the seconds of each stage of the per-sample path (``node_stages``:
decode, E2E check and protect, SecOC MAC, encode, step, telemetry, the plant's advance and sample, the step log,
the send and receive system calls; inclusive CPU seconds under the profiler, so a stage's callees are in it too and
the stages overlap: encode holds the E2E protect, decode the E2E check).

Per case: lateness p50/p99/max and deadline misses (plant node; a miss is a sample started
more than 1/8 period late), sensor -> torque round trip p50/p99/max (plant node, wall clock),
bus load (every frame of the run from the MCAP, exact bit stuffing, against the case's
bitrate; the nodes' frames over the run's duration, and all frames incl. the rogue's over the log's span), foreign frames the tap saw, the load average at the start,
``host_idle_fraction`` (the CPUs' idle time over the run, ``/proc/stat``: near 0 on a loaded host, where no CPU
halts; the quiet host's idle CPUs are where the nodes' CPU-latency bound acts, ``hil.nodes.realtime``) and
``node_realtime`` (each node's scheduling policy, priority and CPU-latency bound as it reported them). With ``--repeat`` > 1 each
figure is the median over the runs (and the runs are listed, each with the controller's final state, the
faults detected and whether the harness stalled; ``unanswered_samples_max``: the worst run, the one a median hides). Goals: at 8 ms <= 1
miss, lateness p99 <= 0.2 ms, round trip p99 <= 1 ms (<= 1.5 ms with the 2,000 frames/s
rogue; issue 24: <= 0.3 ms over UDS); lock-step run >= 50x, command >= 30x (UDS); at 1 kHz misses
<= 1 %, round trip p99 <= 0.8 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from hil.logs.digest import LiveDigest
from hil.logs.mcap_log import RunLog, frame_data, logged_frames, read_run
from hil.nodes.step_log import read_step_log
from hil.nodes.timing import percentiles
from hil.rig.busload import frame_bits
from hil.rig.rogue import foreign_ids, start_rogue, stop_rogue
from hil.can.transport import open_bus, start_broker
from hil.can.transport.uds import CHANNEL_PREFIX, socket_path
from hil.can.protocol import Decoder, SampleUnwrapper, codec, frame_id
from hil.core.controllers import FIXED_STEPS, HIL_CONTROLLER_KINDS
from hil.core.settings import prepare
from hil.logs.report import FIGURE_WORKER_NAME
from hil.rig.run import BROKER_NAME, SPAWN_NODES_ENV, node_role, raise_broker, run_hil
from hil.rig.scenario import scenario_from_dict, with_overrides
from hil.rig.tap import TapLog
from hil.studies.closed_loop import ClosedLoop

PAPER_PERIOD_S = 0.008
PAPER_BITRATE_BPS = 500_000
FAST_BITRATE_BPS = 1_000_000
ROGUE_START_S = 0.5
UDS_SOCKET = "bus.sock"
SITECUSTOMIZE = """import atexit, cProfile, os, sys, time
_profile = cProfile.Profile(time.process_time)
_profile.enable()
def _dump():
    _profile.disable()
    name = "-".join(a.rsplit("/", 1)[-1] for a in sys.argv[1:2]) or "python"
    _profile.dump_stats(os.path.join(os.environ["FLEXLINK_CPROFILE_DIR"], f"{name}-{os.getpid()}.prof"))
atexit.register(_dump)
"""
"""Profiles every Python process started with it on ``PYTHONPATH`` (``--cprofile``), in CPU time (``process_time``:
a process waiting or preempted on a loaded host counts nothing)."""


def bus_load(mcap: Path, duration_s: float, bitrate_bps: int) -> tuple[float, float]:
    """(the run's own frames over ``duration_s``, all frames incl. the rogue's over the log's span) / bitrate."""
    frames = read_run(mcap).messages["/can/frames"]
    rogue, own, total = set(foreign_ids()), 0, 0
    for m in frames:
        bits = frame_bits(m.data["id"], frame_data(m.data))
        total += bits
        own += 0 if m.data["id"] in rogue else bits
    span_s = frames[-1].data["timestamp_s"] - frames[0].data["timestamp_s"] if len(frames) > 1 else duration_s
    return own / duration_s / bitrate_bps, total / span_s / bitrate_bps


def _channel(channel: str, tmp: Path) -> str:
    """``auto`` -> vcan0 when it opens, else a UDS socket path (the run starts its broker there)."""
    if channel != "auto":
        return channel
    try:
        open_bus("vcan0").shutdown()
        return "vcan0"
    except Exception:  # noqa: BLE001 - no SocketCAN here: the UDS broker
        return f"uds:{tmp / UDS_SOCKET}"


def lockstep_command(args: argparse.Namespace, channel: str, out: Path) -> dict:
    """A lock-step ``flexlink hil run`` from the shell: its wall clock until it returned and its JSON summary."""
    command = [sys.executable, "-m", "hil", "hil", "run", "--timing", "lockstep", "--duration-s", f"{args.lockstep_s:g}",
               "--controller", args.controller, "--fixed-step", args.fixed_step, "--channel", channel, "--out", str(out),
               "--json"]
    env = dict(os.environ)
    if args.cprofile is not None:
        args.cprofile.mkdir(parents=True, exist_ok=True)
        hook = out.parent / "cprofile-hook"
        hook.mkdir(exist_ok=True)
        (hook / "sitecustomize.py").write_text(SITECUSTOMIZE)
        env |= {"PYTHONPATH": os.pathsep.join(filter(None, [str(hook), env.get("PYTHONPATH")])),
                "FLEXLINK_CPROFILE_DIR": str(args.cprofile.resolve()), SPAWN_NODES_ENV: "1"}  # a profile per node
    load_average = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started_s = time.time()
    with tempfile.TemporaryFile("w+") as stderr:
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=stderr, text=True, env=env)
        reader = threading.Thread(target=lambda: output.append(process.stdout.read()))
        output: list[str] = []
        reader.start()
        cpu_by_process = _follow_cpu(process)
        reader.join()
        returned_s = time.time()
        stderr.seek(0)
        errors = stderr.read()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the command and the processes it waited for
    cpu_s = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    if process.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(command)} exited {process.returncode}: {errors.strip()}")
    summary = json.loads(output[0])
    return {"summary": summary, "load_average": load_average, "started_s": started_s, "returned_s": returned_s,
            "cpu_s": cpu_s, "cpu_s_by_process": cpu_by_process}


CPU_SAMPLE_S = 0.25


def _follow_cpu(process: subprocess.Popen) -> dict[str, float]:
    """Until ``process`` ends: the CPU seconds (user + system) of it and of each process it started, by role
    (orchestrator, broker, plant, controller), from ``/proc/<pid>/stat`` every ``CPU_SAMPLE_S`` (a process's
    last tenth of a second before it ends is missed)."""
    seen: dict[int, tuple[str, float]] = {}
    tick_s = 1.0 / os.sysconf("SC_CLK_TCK")
    while process.poll() is None:
        for pid, role in _tree(process.pid).items():
            try:
                fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            known = seen.get(pid, (role,))[0]  # an ending process (a zombie) has no command line left
            seen[pid] = (known if known != "other" else role, (int(fields[11]) + int(fields[12])) * tick_s)
        time.sleep(CPU_SAMPLE_S)
    by_role: dict[str, float] = {}
    for role, cpu_s in seen.values():
        by_role[role] = by_role.get(role, 0.0) + cpu_s
    return by_role


FORKED_ROLES = {BROKER_NAME: "broker", FIGURE_WORKER_NAME: "figures"}
"""The roles of the processes ``hil run`` forks besides the nodes, by process name (their command line is its own)."""


def _process_name(pid: int) -> str | None:
    try:
        return Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return None


def _tree(root: int) -> dict[int, str]:
    """``root`` and its descendants, each with its role (from its command line)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    roles, todo = {}, [root]
    while todo:
        pid = todo.pop()
        try:
            argv = (Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0"))
        except OSError:
            continue
        words = [a.decode(errors="replace") for a in argv]
        roles[pid] = "orchestrator" if pid == root else node_role(pid) or FORKED_ROLES.get(_process_name(pid)) or (
            "broker" if "hil.can.transport" in words else "other")
        todo += children.get(pid, [])
    return roles


def stage_profile(run: dict, out: Path, node_id: int = 0) -> dict[str, float | None]:
    """Seconds per stage of one lock-step command (``lockstep_command``), from what the run leaves behind.

    The clocks: the command's start and return (this process), the broker's receive stamps of the frames
    in ``/can/frames`` (every node's first frame, the first SensorFrame, the last PlantTruthAngles), and the
    modification times of the run directory's files (``scenario.json`` is written just before the nodes
    start, ``run.mcap`` finalised after the summary, ``run.loop.png`` and ``run.timing.png`` drawn by the figure
    worker from the plant's end on, beside the teardown, ``run.report.md`` written while they are drawn). Stages:
    ``orchestrator_start_s`` (interpreter, the CLI's imports, scenario, key, broker, tap), ``controller_start_s`` /
    ``plant_start_s`` (fork or spawn to the node's first heartbeat: set-up, bus; a spawned node's interpreter and
    imports too), ``handshake_s`` (both up to the first sample: enable), ``loop_s`` (first to last sample),
    ``teardown_s`` (last sample to the finalised MCAP: the wind-down, nodes stopped, summary), ``figures_s`` (last
    sample to the last figure written: drawn beside the teardown), ``report_and_plots_s`` (the finalised MCAP to the
    last of the report and figures: what the command still waits for after its teardown), ``exit_s`` (printing the
    summary, interpreter exit), ``total_s``.
    ``report_read_s`` (``build_report`` reading the MCAP: the pass the command no longer makes),
    ``matplotlib_import_s`` and ``plots_s`` (``write_report``) split the report again in this process;
    ``cpu_s`` is the CPU time (user + system) of the command and every process it started, ``cpu_s_<role>``
    that of each (orchestrator, broker, plant, controller, figures; ``_follow_cpu``): on a loaded host the figures
    that grow least with the other processes' load.
    """
    from hil.logs.report import build_report, write_report  # noqa: PLC0415 - only this stage needs matplotlib

    def mtime(name: str) -> float | None:
        path = out / name
        return path.stat().st_mtime if path.exists() else None

    frames = read_run(out / "run.mcap").messages["/can/frames"]
    first: dict[int, float] = {}
    last_truth = None
    truth_id = frame_id("PlantTruthAngles", node_id)
    for m in frames:
        first.setdefault(m.data["id"], m.data["timestamp_s"])
        if m.data["id"] == truth_id:
            last_truth = m.data["timestamp_s"]
    spawned = mtime("scenario.json")
    first_sample = first.get(frame_id("SensorFrame", node_id))
    heartbeats = {node: first.get(frame_id(f"Heartbeat{node.title()}", node_id)) for node in ("controller", "plant")}
    figures = max((t for t in (mtime("run.loop.png"), mtime("run.timing.png")) if t is not None), default=None)
    finalised, report_md = mtime("run.mcap"), mtime("run.report.md")
    reported = max((t for t in (figures, report_md) if t is not None), default=None)
    marks = [run["started_s"], spawned, first_sample, last_truth, finalised, reported, run["returned_s"]]
    names = ["orchestrator_start_s", "nodes_start_and_handshake_s", "loop_s", "teardown_s", "report_and_plots_s",
             "exit_s"]
    stages = {name: None if a is None or b is None else b - a for name, a, b in zip(names, marks, marks[1:])}
    stages["figures_s"] = None if figures is None or last_truth is None else figures - last_truth
    for node, heard in heartbeats.items():
        stages[f"{node}_start_s"] = None if heard is None or spawned is None else heard - spawned
    up = max((t for t in heartbeats.values() if t is not None), default=None)
    stages["handshake_s"] = None if up is None or first_sample is None else first_sample - up
    started = time.perf_counter()
    report = build_report(out / "run.mcap")
    read_s = time.perf_counter() - started
    started = time.perf_counter()
    import matplotlib  # noqa: PLC0415 - timed apart: the command imports it once, for its first figure

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: PLC0415, F401

    matplotlib_import_s = time.perf_counter() - started
    with tempfile.TemporaryDirectory() as again:
        started = time.perf_counter()
        write_report(report, again)
        plots_s = time.perf_counter() - started
    stages |= {"report_read_s": read_s, "matplotlib_import_s": matplotlib_import_s, "plots_s": plots_s, "total_s": run["returned_s"] - run["started_s"],
               "cpu_s": run["cpu_s"], **{f"cpu_s_{role}": cpu_s for role, cpu_s in sorted(run["cpu_s_by_process"].items())}}
    return stages


def _stage_functions() -> dict[str, tuple[tuple[str, int, str], ...]]:
    """The per-sample stages ``node_stages`` reports, each the ``pstats`` keys (file, first line, name) of the
    functions whose inclusive time it is (none nested in another of its stage)."""
    from firmware_model.c_controller import CController  # noqa: PLC0415
    from firmware_model.fixed_controller import FixedController  # noqa: PLC0415
    from hil.can.e2e import E2EChecker, protect  # noqa: PLC0415
    from hil.can.protocol import Decoder, Encoder  # noqa: PLC0415
    from hil.can.secoc import Key  # noqa: PLC0415
    from hil.core.plant import Plant  # noqa: PLC0415
    from hil.nodes.step_log import StepLog  # noqa: PLC0415

    def keys(*functions) -> tuple[tuple[str, int, str], ...]:
        return tuple((f.__code__.co_filename, f.__code__.co_firstlineno, f.__code__.co_name) for f in functions)

    def builtin(*names: str) -> tuple[tuple[str, int, str], ...]:
        return tuple(("~", 0, name) for name in names)

    return {
        "decode": keys(Decoder.decode), "e2e_check": keys(E2EChecker.check), "e2e_protect": keys(protect),
        "secoc_mac": keys(Key.mac), "encode": keys(Encoder.encode),
        "controller_step": keys(CController.step, FixedController.step),
        "telemetry": keys(CController.telemetry, FixedController.telemetry),
        "plant_advance": keys(Plant.advance), "plant_sample": keys(Plant.sample), "step_log": keys(StepLog.append),
        "send_syscall": builtin("<method 'send' of '_socket.socket' objects>"),
        "recv_syscall": builtin("<method 'recv' of '_socket.socket' objects>",
                                "<method 'recv_into' of '_socket.socket' objects>"),
    }


def node_stages(prof: Path) -> dict[str, float]:
    """CPU seconds per stage (``_stage_functions``, inclusive) of one process's cProfile dump, and its ``total_s``."""
    import pstats  # noqa: PLC0415 - only --cprofile needs it

    stats = pstats.Stats(str(prof)).stats
    stages = {stage: sum(stats[key][3] for key in keys if key in stats) for stage, keys in _stage_functions().items()}
    stages["total_s"] = max(entry[3] for entry in stats.values())
    return {name: round(value, 3) for name, value in stages.items()}


def inprocess_wall_s(args: argparse.Namespace) -> float:
    """Wall time [s] of the lock-step scenario's loop in process (``ClosedLoop``: the same arithmetic, no bus)."""
    scenario = scenario_from_dict(with_overrides({"name": "bench-inprocess", "controller": args.controller},
                                                 duration_s=args.lockstep_s, timing="lockstep",
                                                 period_s=PAPER_PERIOD_S, bitrate_bps=PAPER_BITRATE_BPS))
    parts = prepare(scenario.settings)
    started = time.perf_counter()
    ClosedLoop(parts.plant, parts.controller, parts.reference, record_telemetry=False).run(scenario.settings.duration_s)
    return time.perf_counter() - started


def tap_cpu_s(mcap: Path) -> dict[str, float | int]:
    """CPU seconds of the tap's logging of a run's frames (read back from ``mcap``), frame by frame (every frame
    decoded and logged on its own) and in blocks (``hil.logs.block_log``: what ``hil run`` does), each into a
    fresh MCAP with the run's digest as observer; the receive itself is not in it."""
    frames = logged_frames(read_run(mcap))
    cpu: dict[str, float | int] = {"frames": len(frames)}
    for name, blocks in (("frame_by_frame", False), ("blocks", True), ("frame_by_frame_again", False), ("blocks_again", True)):
        with tempfile.TemporaryDirectory(prefix="bench-tap-") as out:
            decoder = Decoder(0)
            started = time.process_time()
            with RunLog(Path(out) / "tap.mcap") as log:
                log.observer = LiveDigest(log, decoder)
                tap = TapLog(log, decoder, blocks=blocks)
                for frame, direction in frames:
                    tap.add(frame, direction)
                    tap.decode_pending(0.002)
                tap.decode_all()
            cpu[name] = time.process_time() - started
    return cpu


def _lockstep(args: argparse.Namespace, channel: str, tmp: Path) -> dict:
    """The lock-step figures: the command's and the run's speed, the in-process ceiling, the stage profile."""
    out = tmp / "lockstep"
    run = lockstep_command(args, channel, out)
    summary = run["summary"]
    inprocess_s = inprocess_wall_s(args)
    duration_s = summary["duration_s"]
    return {
        "lockstep_cli_speedup": duration_s / (run["returned_s"] - run["started_s"]),
        "lockstep_run_speedup": duration_s / summary["wall_s"] if summary["wall_s"] else None,
        "inprocess_speedup": duration_s / inprocess_s,
        "lockstep_profile": stage_profile(run, out) | {"inprocess_loop_s": inprocess_s},
        "lockstep_passed": summary["passed"], "lockstep_duration_s": duration_s,
        "lockstep_roundtrip_s": summary["roundtrip_s"], "lockstep_load_average": run["load_average"],
        "lockstep_transport": summary["transport"], "lockstep_tap_cpu_s": tap_cpu_s(out / "run.mcap"),
        "lockstep_controller_step": summary.get("controller_step"),
        **({} if args.cprofile is None else {"lockstep_node_profile": {
            prof.stem.rsplit("-", 1)[0]: node_stages(prof) for prof in sorted(args.cprofile.glob("*.prof"))}}),
    }


def _run_once(args: argparse.Namespace, channel: str, out: Path, *, period_s: float, bitrate_bps: int,
              rogue_hz: float, timing: str, duration_s: float, controller: str | None = None) -> dict:
    kind = controller or args.controller
    scenario = scenario_from_dict(with_overrides({"name": f"bench-{timing}", "controller": kind},
                                                 duration_s=duration_s, timing=timing, period_s=period_s,
                                                 bitrate_bps=bitrate_bps))
    load_average = os.getloadavg()[0]
    idle_before = _cpu_times()
    rogue = broker = None
    if rogue_hz > 0:
        if channel.startswith(CHANNEL_PREFIX):  # the rogue needs the broker before the run: start it as run_hil would
            broker = start_broker(socket_path(channel))
            raise_broker(broker.process.pid, timing)
        rogue = start_rogue(channel, rogue_hz)
        time.sleep(ROGUE_START_S)
    try:
        summary = run_hil(scenario, channel, out).summary
    finally:
        if rogue is not None:
            stop_rogue(rogue)
        if broker is not None:
            broker.stop()
    steps = round(summary["duration_s"] / period_s) or 1
    idle_after = _cpu_times()
    return {
        "load_average": load_average, "lateness_s": summary["lateness_s"],
        "deadline_misses": summary["deadline_misses"], "unanswered_samples": summary["unanswered_samples"],
        "miss_fraction": None if summary["deadline_misses"] is None else summary["deadline_misses"] / steps,
        "roundtrip_s": summary["roundtrip_s"], "duration_s": summary["duration_s"], "wall_s": summary["wall_s"],
        **_loads(summary, bitrate_bps),
        "foreign_frames": summary["foreign_frames"], "passed": summary["passed"], "transport": summary["transport"],
        "controller_state": summary["controller_state"], "invalid": summary["invalid"],
        "faults_detected": summary["faults_detected"],
        "roundtrip_hops_s": roundtrip_hops(Path(summary["mcap"]), out / "plant.steps", scenario.node_id),
        "host_idle_fraction": _idle_fraction(idle_before, idle_after), "node_realtime": _node_realtime(out),
    }


def _cpu_times() -> tuple[int, int] | None:
    """(idle, total) jiffies of all CPUs from ``/proc/stat`` (idle and iowait as idle); None where there is none."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError):
        return None
    return fields[3] + fields[4], sum(fields)


def _idle_fraction(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float | None:
    """The CPUs' idle share of the time between two ``_cpu_times`` readings (None without both)."""
    if before is None or after is None or after[1] == before[1]:
        return None
    return (after[0] - before[0]) / (after[1] - before[1])


def _node_realtime(out: Path) -> dict[str, dict | None]:
    """Each node's ``realtime`` report (policy, priority, CPU-latency bound: ``hil.nodes.realtime``)."""
    states = {}
    for node in ("plant", "controller"):
        try:
            states[node] = json.loads((out / f"{node}.json").read_text()).get("realtime")
        except (OSError, ValueError):
            states[node] = None
    return states


HOPS = ("plant_to_broker", "broker_to_broker", "controller_step", "controller_rest", "broker_to_plant")


def roundtrip_hops(mcap: Path, steps_path: Path, node_id: int = 0) -> dict[str, dict[str, float | None]] | None:
    """The sensor -> torque round trip of every answered sample split into its hops [s] (p50/p99/max each).

    Clocks (all ``time.time()`` of this host): the plant's record of the sample (``wall_s``: when it began
    building the sample's frames; ``roundtrip_s``: until it took the torque frame), the broker's receive
    stamps of that sample's SensorFrame and of the TorqueCommand answering it (``/can/frames``), and the
    controller's own ``step_time_us`` (TelemetryTiming). ``plant_to_broker``: sampling, encoding, send
    (the first sample's Setpoint with its SecOC in front; every sample's own SecOcAuth is built after the send), the
    broker's wake-up; ``broker_to_broker``: the fan-out to the controller, its wake-up, decode, step,
    encode and send, the broker's wake-up (of which ``controller_step`` is the step and ``controller_rest``
    the rest); ``broker_to_plant``: the fan-out to the plant, its wake-up and decode. None when the log
    has not one SensorFrame per sample.
    """
    steps = read_step_log(steps_path)
    frames = read_run(mcap).messages["/can/frames"]
    ids = {name: frame_id(name, node_id) for name in ("SensorFrame", "TorqueCommand", "TelemetryTiming")}
    sensor_s, torque_s, step_s = [], {}, {}
    torque_samples, timing_samples = SampleUnwrapper(), SampleUnwrapper()
    for m in frames:
        frame_id_ = m.data["id"]
        if frame_id_ == ids["SensorFrame"]:
            sensor_s.append(m.data["timestamp_s"])
        elif frame_id_ == ids["TorqueCommand"]:
            sample = torque_samples.update(codec("TorqueCommand").decode(frame_data(m.data))["sample_counter"])
            torque_s.setdefault(sample, m.data["timestamp_s"])
        elif frame_id_ == ids["TelemetryTiming"]:
            signals = codec("TelemetryTiming").decode(frame_data(m.data))
            step_s[timing_samples.update(signals["sample_counter"])] = signals["step_time_us"] * 1e-6
    if len(sensor_s) != len(steps):
        return None
    hops: dict[str, list[float]] = {hop: [] for hop in HOPS}
    for row in steps[steps["answered"]]:
        k = int(row["sample"])
        if k not in torque_s:
            continue
        first, middle = sensor_s[k] - row["wall_s"], torque_s[k] - sensor_s[k]
        hops["plant_to_broker"].append(first)
        hops["broker_to_broker"].append(middle)
        hops["broker_to_plant"].append(row["roundtrip_s"] - first - middle)
        if k in step_s:
            hops["controller_step"].append(step_s[k])
            hops["controller_rest"].append(middle - step_s[k])
    return {hop: percentiles(values) for hop, values in hops.items()}


def _loads(summary: dict, bitrate_bps: int) -> dict:
    if not summary["duration_s"]:
        return {"bus_load": None, "bus_load_with_rogue": None}
    own, total = bus_load(Path(summary["mcap"]), summary["duration_s"], bitrate_bps)
    return {"bus_load": own, "bus_load_with_rogue": total}


def _median(runs: list[dict]) -> dict:
    """Each figure's median over ``runs`` (nested percentile dicts key by key), plus the runs."""
    def med(values):
        values = [v for v in values if v is not None]
        return statistics.median(values) if values else None

    keys = ("load_average", "deadline_misses", "miss_fraction", "bus_load", "bus_load_with_rogue", "foreign_frames",
            "wall_s", "unanswered_samples", "host_idle_fraction")
    result = {k: med([r[k] for r in runs]) for k in keys}
    for key in ("lateness_s", "roundtrip_s"):
        result[key] = {q: med([r[key][q] for r in runs]) for q in ("p50", "p99", "max")}
    hops = [r["roundtrip_hops_s"] for r in runs if r["roundtrip_hops_s"] is not None]
    result["roundtrip_hops_s"] = {hop: {q: med([h[hop][q] for h in hops]) for q in ("p50", "p99", "max")}
                                  for hop in HOPS} if hops else None
    result["passed_runs"] = sum(bool(r["passed"]) for r in runs)
    result["unanswered_samples_max"] = max((r["unanswered_samples"] or 0 for r in runs), default=None)
    result["runs"] = runs
    return result


def _case(args, channel, tmp, name, **kw) -> dict:
    runs = [_run_once(args, channel, tmp / f"{name}-{i}", **kw) for i in range(args.repeat)]
    return {"period_s": kw["period_s"], "bitrate_bps": kw["bitrate_bps"], "rogue_hz": kw["rogue_hz"],
            "controller": kw.get("controller") or args.controller, "repeat": args.repeat, **_median(runs)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=60.0, help="real-time run length [s] (default 60)")
    parser.add_argument("--lockstep-s", type=float, default=60.0,
                        help="lock-step run length [s] (default 60; 0: skip it, the figures then printed, not kept)")
    parser.add_argument("--repeat", type=int, default=3, help="real-time runs per case, medians reported (default 3)")
    parser.add_argument("--rogue-hz", default="0,1000,2000", help="rogue sender rates [frames/s] (default 0,1000,2000)")
    parser.add_argument("--fast-period-s", type=float, default=0.001, help="fast-mode period [s] (default 0.001; 0: skip)")
    parser.add_argument("--controller", default="fixed", choices=HIL_CONTROLLER_KINDS,
                        help="controller kind (default fixed)")
    parser.add_argument("--fixed-step", default="auto", choices=FIXED_STEPS,
                        help="the lock-step command's --fixed-step (default auto: the compiled C step where it builds)")
    parser.add_argument("--step-controller", default="c", choices=("", *HIL_CONTROLLER_KINDS),
                        help="also run the 8 ms no-rogue case with this controller kind, as realtime_8ms_rogue_0_<kind> "
                             "(default c: the compiled C step a drive runs, bit-exact with fixed; '' skips it)")
    parser.add_argument("--channel", default="auto", help="vcan0, uds:PATH or auto (default)")
    parser.add_argument("--cprofile", type=Path, metavar="DIR",
                        help="profile every process of the lock-step command into DIR (slows it: not the figures)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    rates = [float(r) for r in args.rogue_hz.split(",") if r.strip()]
    with tempfile.TemporaryDirectory(prefix="bench-hil-") as tmp_name:
        tmp = Path(tmp_name)
        channel = _channel(args.channel, tmp)
        common = {"timing": "realtime", "duration_s": args.duration_s}
        cases = {f"realtime_8ms_rogue_{int(r)}": _case(args, channel, tmp, f"rt-{int(r)}", period_s=PAPER_PERIOD_S,
                                                        bitrate_bps=PAPER_BITRATE_BPS, rogue_hz=r, **common)
                 for r in rates}
        if args.step_controller and args.step_controller != args.controller:  # the round trip with the C step
            cases[f"realtime_8ms_rogue_0_{args.step_controller}"] = _case(
                args, channel, tmp, f"rt-0-{args.step_controller}", period_s=PAPER_PERIOD_S, bitrate_bps=PAPER_BITRATE_BPS,
                rogue_hz=0.0, controller=args.step_controller, **common)
        if args.fast_period_s > 0:
            cases["realtime_fast"] = _case(args, channel, tmp, "fast", period_s=args.fast_period_s,
                                           bitrate_bps=FAST_BITRATE_BPS, rogue_hz=0.0, **common)
        lockstep = _lockstep(args, channel, tmp) if args.lockstep_s > 0 else {}
    transport = next(iter(cases.values()))["runs"][0]["transport"] if cases else lockstep["lockstep_transport"]
    result = {"transport": transport, "controller": args.controller, "duration_s": args.duration_s,
              "cpu": _cpu(), **cases, **lockstep}
    if args.json and not lockstep:  # a partial run (e.g. only 1 kHz: --rogue-hz '' --lockstep-s 0) is not the record
        print(json.dumps(result))
    elif args.json:
        from _results import publish  # also writes benchmarks/results/bench_hil.json
        publish("bench_hil", result)
    else:
        print(_text(result))
    return 0


def _cpu() -> str:
    return f"{os.cpu_count()} CPUs"


def _ms(stats: dict) -> str:
    return " / ".join("n/a" if stats[q] is None else f"{stats[q] * 1e3:.3f}" for q in ("p50", "p99", "max"))


def _percent(fraction: float | None) -> str:
    return "n/a" if fraction is None else f"{fraction * 100:.1f} %"


def _text(result: dict) -> str:
    lines = [f"HIL bench, {result['controller']} controller over {result['transport']} ({result['cpu']})"]
    for name, case in result.items():
        if not isinstance(case, dict) or "runs" not in case:
            continue
        lines.append(f"  {name}: {case['controller']} controller, period {case['period_s'] * 1e3:g} ms, "
                     f"{case['bitrate_bps'] // 1000} kbit/s, rogue "
                     f"{case['rogue_hz']:g} frames/s, median of {case['repeat']} (load average {case['load_average']:.1f}, "
                     f"CPUs idle {_percent(case['host_idle_fraction'])})")
        lines.append(f"    lateness p50/p99/max [ms] {_ms(case['lateness_s'])}; deadline misses {case['deadline_misses']} "
                     f"({case['miss_fraction'] * 100:.2f} %; runs: {[r['deadline_misses'] for r in case['runs']]})")
        lines.append(f"    round trip p50/p99/max [ms] {_ms(case['roundtrip_s'])} (unanswered samples, runs: "
                     f"{[r['unanswered_samples'] for r in case['runs']]}); bus load {case['bus_load'] * 100:.1f} % "
                     f"({case['bus_load_with_rogue'] * 100:.1f} % with the rogue); foreign frames {case['foreign_frames']}")
        lines.append("    runs: controller at the end " + ", ".join(
            f"{r['controller_state']}{' (harness stall: invalid)' if r['invalid'] else ''}" for r in case["runs"]))
        for hop, stats in (case["roundtrip_hops_s"] or {}).items():
            lines.append(f"      {hop} p50/p99/max [ms] {_ms(stats)}")
    if "lockstep_duration_s" not in result:
        return "\n".join(lines)
    lines.append(f"  lock-step {result['lockstep_duration_s']:g} s ({result.get('lockstep_controller_step')} step): "
                 f"command {result['lockstep_cli_speedup']:.1f}x real time, "
                 f"run {result['lockstep_run_speedup']:.1f}x, in process {result['inprocess_speedup']:.1f}x "
                 f"(load average {result['lockstep_load_average']:.1f})")
    tap = result["lockstep_tap_cpu_s"]
    lines.append(f"    tap logging of its {tap['frames']} frames [s CPU]: frame by frame {tap['frame_by_frame']:.3f} / "
                 f"{tap['frame_by_frame_again']:.3f}, blocks {tap['blocks']:.3f} / {tap['blocks_again']:.3f}")
    lines.append("    stages [s]: " + ", ".join(f"{k.removesuffix('_s')} {v:.3f}" for k, v in result["lockstep_profile"].items()
                                               if v is not None))
    for process, stages in result.get("lockstep_node_profile", {}).items():
        lines.append(f"    {process} under cProfile [s]: " + ", ".join(f"{k} {v:.3f}" for k, v in stages.items() if v))
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
