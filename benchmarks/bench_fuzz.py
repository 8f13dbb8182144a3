"""Fuzz benchmark: random frames (``hil.nodes.fuzz``) through both node cores, in process or over a UDS broker.

    python benchmarks/bench_fuzz.py [--frames 1000000] [--seed 1] [--json]
    python benchmarks/bench_fuzz.py --broker [--frames 100000] [--bitrate 500000] [--json]

Both cores run a genuine loop (the controller enabled by an authenticated command, one plant
sample per ``--per-sample`` fuzz frames) and every fuzz frame goes to both: random bytes on every
flexlink id with DLC 0..8, DBC messages with valid and flipped CRCs and random counters, SecOcAuth
frames made with a wrong key, replays of earlier frames, in random order. Reported: frames per
second, crashes (any exception: the run stops and says where), torque taken outside RUN (a
non-zero plant torque from a frame that did not say RUN, ``hil.nodes.fuzz.plant_takes``: must be 0), and the
accounting check (every frame in exactly one decoder counter) with the counters of both cores.

``--broker`` (``run_broker``): a real UDS broker process (``hil.can.transport``), the two node
cores each behind their own ``UdsBus`` with the node's receive filters, the host's authenticated
mode commands over the bus (enable; reset + enable after each FAULT, ``_Host``), and a fuzzer
*client process* (``fuzz_client``, frames built before the run starts) sending the frames at
full bus load: as fast as the bitrate allows for worst-case classic frames
(``hil.rig.busload.WORST_FRAME_BITS`` = 135 bits, 8 data bytes, worst-case stuffing, interframe
space), i.e. ``bitrate / 135`` frames per second (3,703.7/s at 500 kbit/s), on an absolute
schedule. The nodes run in real time meanwhile (one plant sample every 8 ms of wall clock, the
controller answering over the bus). Reported: crashes (an exception in either core, or a node that
went deaf or silent: once every fuzz frame is delivered, ``TAIL_SAMPLES`` more samples must still
bring each node frames of the other), torque applied outside RUN, and the accounting: for each node, ``received`` = the
genuine frames the other node and the host sent that pass its filters + the fuzz frames that pass them
(the filtered-out rest is computed from the fuzzer's id histogram with the broker's own
``FrameFilter``), and ``received`` = accepted + every rejection counter.
"""

from __future__ import annotations

import argparse
import json
import random
import select
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import can

from firmware_model.interface import ControllerState
from hil.can.contract import ModeCode
from hil.can.protocol import Encoder
from hil.can.secoc import Key, SecOcSender
from hil.core.settings import SimSettings, prepare
from hil.nodes.controller_node import ControllerNode
from hil.nodes.fuzz import check_accounting, plant_takes, random_frames
from hil.nodes.plant_node import PlantNode

KEY = Key(bytes(range(16)))
PERIOD_S = 0.008
"""The plant's sample period in the broker run (the default scenario's)."""
TAIL_SAMPLES = 50
"""Samples after every fuzz frame was delivered (0.4 s): each node must still receive the other's (and the
host's) frames over the bus."""
QUIET_S = 0.2
HOST_RETRY_S = 0.1
"""The host's mode commands are at least this far apart (s)."""
READY = "ready"
"""The fuzzer client's first line: its frames are built and it starts sending (the run starts then)."""
"""The run ends once no frame arrived at either node for this long after the last sample (s)."""


def run(frames: int, seed: int, per_sample: int) -> dict:
    """Push ``frames`` fuzz frames through both cores (module docstring); the counts."""
    parts = prepare(SimSettings(controller="fixed", duration_s=frames / per_sample * 0.008 + 1.0))
    plant, controller = PlantNode(parts.plant, parts.reference, key=KEY), ControllerNode(parts.controller, key=KEY)
    for frame in SecOcSender(KEY).secure("ModeCommand", Encoder(0).encode("ModeCommand", {"command": ModeCode.ENABLE})):
        controller.on_frame(frame, 0.0)
    rng = random.Random(seed)
    fuzz = random_frames(rng, Key(bytes(16)), frames)
    torque_outside_run = crashes = 0
    now = 0.0
    started = time.perf_counter()
    try:
        for i, frame in enumerate(fuzz):
            if i % per_sample == 0:
                if plant.in_sample:
                    plant.end_sample()
                now += 0.008
                for genuine in plant.begin_sample(now):
                    for answer in controller.on_frame(genuine, now):
                        plant.on_frame(answer, now)
                controller.poll(now)
            torque_outside_run += plant_takes(plant, frame, now)[1]
            for answer in controller.on_frame(frame, now):
                plant.on_frame(answer, now)
    except Exception as error:  # a crash is the finding: report it, do not hide it
        crashes = 1
        print(f"crash after {i} frames: {error!r} on {frame}")
    elapsed_s = time.perf_counter() - started
    check_accounting(plant.counters())
    check_accounting(controller.counters())
    return {"frames": frames, "seconds": elapsed_s, "frames_per_s": frames / elapsed_s, "crashes": crashes,
            "torque_outside_run_applied": torque_outside_run, "accounting": "ok",
            "plant": plant.counters() | {"conflicts": plant.conflicts, "torque_outside_run": plant.torque_outside_run},
            "controller": controller.counters() | {"state": controller.state.name}}


def full_load_rate_hz(bitrate_bps: int) -> float:
    """Frames per second a ``bitrate_bps`` bus carries back to back at worst-case frame length."""
    from hil.rig.busload import WORST_FRAME_BITS

    return bitrate_bps / WORST_FRAME_BITS


def fuzz_client(channel: str, frames: int, seed: int, rate_hz: float) -> dict:
    """Build ``frames`` fuzz frames, print ``READY``, send them on ``channel`` at ``rate_hz`` (frames/s; frame n
    due at start + n / rate_hz, a sender behind schedule sends at once); the achieved rate and the id
    histogram (for the filters)."""
    from hil.can.transport import open_bus
    from hil.rig.rogue import DEAF_FILTER

    fuzz = list(random_frames(random.Random(seed), Key(bytes(16)), frames))
    ids = Counter(frame.arbitration_id for frame in fuzz)
    with open_bus(channel, can_filters=DEAF_FILTER) as bus:
        print(READY, flush=True)  # the frames are built: the run may start
        start_s = time.perf_counter()
        for n, frame in enumerate(fuzz):
            ahead_s = start_s + n / rate_hz - time.perf_counter()
            if ahead_s > 0.0002:
                time.sleep(ahead_s)
            bus.send(frame)
        elapsed_s = time.perf_counter() - start_s
    return {"sent": len(fuzz), "seconds": elapsed_s, "rate_hz": len(fuzz) / elapsed_s,
            "ids": {str(i): n for i, n in sorted(ids.items())}}


class _Node:
    """One core behind its own ``UdsBus`` (its receive filters), counting what it sends to each other node."""

    def __init__(self, name: str, core: PlantNode | ControllerNode, channel: str) -> None:
        from hil.can.transport import open_bus
        from hil.can.transport.filters import FrameFilter, check_filters

        self.name, self.core = name, core
        self.filter = FrameFilter(check_filters(core.receive_filters()))
        self.bus = open_bus(channel, can_filters=core.receive_filters())
        self.genuine_received = 0  # frames the other node and the host sent that pass this node's filters
        self.peers: list[_Node] = []

    def send(self, frames: list[can.Message]) -> None:
        _send(self.bus, self.peers, frames)


def _send(bus: can.BusABC, peers: list[_Node], frames: list[can.Message]) -> None:
    """Send ``frames`` on ``bus``; count each in every peer whose receive filters pass it."""
    for frame in frames:
        bus.send(frame)
        for peer in peers:
            peer.genuine_received += peer.filter.matches(frame.arbitration_id, frame.is_extended_id)


class _Host:
    """The host's authenticated ModeCommands on a connection of its own that hears nothing: an enable
    when the controller is in INIT/READY, a reset when it is in FAULT (each at most every
    ``HOST_RETRY_S``), as ``hil.rig.host`` recovers; the state is read from the core (the heartbeat's)."""

    def __init__(self, channel: str, peers: list[_Node]) -> None:
        from hil.can.transport import open_bus
        from hil.rig.rogue import DEAF_FILTER

        self.bus = open_bus(channel, can_filters=DEAF_FILTER)
        self.peers = peers
        self.sender, self.encoder = SecOcSender(KEY), Encoder(0)
        self.resets = self.enables = 0
        self._last_s = float("-inf")

    def poll(self, state: ControllerState, now_s: float) -> None:
        if now_s - self._last_s < HOST_RETRY_S or state not in (ControllerState.INIT, ControllerState.READY,
                                                                 ControllerState.FAULT):
            return
        command = ModeCode.RESET if state == ControllerState.FAULT else ModeCode.ENABLE
        self.resets += command == ModeCode.RESET
        self.enables += command == ModeCode.ENABLE
        _send(self.bus, self.peers, self.sender.secure("ModeCommand", self.encoder.encode("ModeCommand",
                                                                                          {"command": command})))
        self._last_s = now_s


def run_broker(frames: int, seed: int, bitrate_bps: int) -> dict:
    """The ``--broker`` run (module docstring): a broker process, both cores on real UDS connections, the
    fuzzer client process at full bus load, real-time samples; the counts."""
    from hil.can.transport.broker import start_broker

    rate_hz = full_load_rate_hz(bitrate_bps)
    duration_s = frames / rate_hz + 60.0
    parts = prepare(SimSettings(controller="fixed", duration_s=duration_s))
    plant_core = PlantNode(parts.plant, parts.reference, key=KEY)
    controller_core = ControllerNode(parts.controller, key=KEY)
    with tempfile.TemporaryDirectory() as tmp, start_broker(Path(tmp) / "bus.sock") as broker:
        plant, controller = _Node("plant", plant_core, broker.channel), _Node("controller", controller_core, broker.channel)
        plant.peers, controller.peers = [controller], [plant]
        host = _Host(broker.channel, [plant, controller])
        with host.bus:
            fuzzer = subprocess.Popen([sys.executable, __file__, "--fuzz-client", broker.channel, "--frames",
                                       str(frames), "--seed", str(seed), "--rate-hz", repr(rate_hz)],
                                      stdout=subprocess.PIPE, text=True)
            if fuzzer.stdout.readline().strip() != READY:
                raise RuntimeError("the fuzzer client did not start")
            result = _realtime_loop(plant, controller, host, fuzzer)
            report = fuzzer.communicate(timeout=60)[0]
            # a crash killed the fuzzer before its report: nothing sent is known
            client = json.loads(report) if report.strip() else {"sent": 0, "seconds": 0.0, "rate_hz": 0.0, "ids": {}}
        broker_alive = broker.process.poll() is None
        for node in (plant, controller):
            node.bus.shutdown()
    fuzz_passing = {node.name: sum(n for i, n in client["ids"].items() if node.filter.matches(int(i), False))
                    for node in (plant, controller)}
    accounting = {}
    for node in (plant, controller):
        counters = node.core.counters()
        check_accounting(counters)
        expected = node.genuine_received + fuzz_passing[node.name]
        accounting[node.name] = {"received": counters["received"], "genuine_received": node.genuine_received,
                                 "fuzz_passing_filters": fuzz_passing[node.name],
                                 "fuzz_dropped_by_filters": client["sent"] - fuzz_passing[node.name],
                                 "reconciles": counters["received"] == expected}
    return {"mode": "broker", "bitrate_bps": bitrate_bps, "full_load_rate_hz": rate_hz, "frames": client["sent"],
            "fuzz_seconds": client["seconds"], "fuzz_rate_hz": client["rate_hz"], "broker_alive": broker_alive,
            **result, "accounting": accounting,
            "plant": plant_core.counters() | {"conflicts": plant_core.conflicts,
                                              "torque_outside_run": plant_core.torque_outside_run},
            "controller": controller_core.counters() | {"state": controller_core.state.name}}


def _drain(node: _Node, now_s: float, on_frame: Callable[[can.Message, float], None]) -> int:
    """Hand every frame waiting on the node's connection to ``on_frame``; frames handled."""
    n = 0
    while (frame := node.bus.recv(0.0)) is not None:
        on_frame(frame, now_s)
        n += 1
    return n


def _realtime_loop(plant: _Node, controller: _Node, host: _Host, fuzzer: subprocess.Popen) -> dict:
    """Samples every ``PERIOD_S`` of wall clock until the fuzzer exited and its frames are delivered, then
    ``TAIL_SAMPLES`` genuine ones."""
    p, c = plant.core, controller.core
    torque_outside_run_applied = crashes = samples = 0
    tail_left = None
    tail_received = {"plant": 0, "controller": 0}
    max_lateness_s = 0.0
    late_samples = 0  # samples started more than one period late
    run_samples = 0  # samples that found the controller in RUN
    next_sample_s = time.time()

    def plant_frame(frame: can.Message, now_s: float) -> None:
        nonlocal torque_outside_run_applied
        answers, taken = plant_takes(p, frame, now_s)
        plant.send(answers)
        torque_outside_run_applied += taken

    def controller_frame(frame: can.Message, now_s: float) -> None:
        controller.send(c.on_frame(frame, now_s))

    def drain_until_quiet() -> None:
        """Every frame still in flight (and the answers to them), until none came for ``QUIET_S``."""
        quiet_since_s = time.time()
        while time.time() - quiet_since_s < QUIET_S:
            select.select([plant.bus.fileno(), controller.bus.fileno()], [], [], QUIET_S)
            if _drain(plant, time.time(), plant_frame) + _drain(controller, time.time(), controller_frame):
                quiet_since_s = time.time()

    try:
        while tail_left is None or tail_left > 0:
            now_s = time.time()
            if now_s >= next_sample_s:
                if p.in_sample:
                    plant.send(p.end_sample())
                plant.send(p.begin_sample(now_s, now_s - next_sample_s))
                max_lateness_s = max(max_lateness_s, now_s - next_sample_s)
                late_samples += now_s - next_sample_s > PERIOD_S
                controller.send(c.poll(now_s))
                host.poll(c.state, now_s)
                samples += 1
                run_samples += c.state == ControllerState.RUN
                next_sample_s += PERIOD_S
                if tail_left is not None:
                    tail_left -= 1
                elif fuzzer.poll() is not None:  # every fuzz frame delivered first: the tail is genuine traffic
                    drain_until_quiet()
                    tail_left = TAIL_SAMPLES
                    before = {node.name: node.core.counters()["received"] for node in (plant, controller)}
                    next_sample_s = time.time()
            select.select([plant.bus.fileno(), controller.bus.fileno()], [], [], max(0.0, next_sample_s - time.time()))
            now_s = time.time()
            _drain(plant, now_s, plant_frame)
            _drain(controller, now_s, controller_frame)
        drain_until_quiet()
        tail_received = {node.name: node.core.counters()["received"] - before[node.name] for node in (plant, controller)}
    except Exception as error:  # a crash is the finding: report it, do not hide it
        crashes = 1
        print(f"crash after {samples} samples: {error!r}", file=sys.stderr)
        fuzzer.kill()
    alive = {name: n > 0 for name, n in tail_received.items()}
    return {"crashes": crashes + sum(not a for a in alive.values()), "samples": samples,
            "alive_after_fuzz": alive, "tail_frames_received": tail_received,
            "torque_outside_run_applied": torque_outside_run_applied,
            "max_sample_lateness_s": max_lateness_s, "late_samples": late_samples, "controller_run_samples": run_samples,
            "host_resets": host.resets, "host_enables": host.enables}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=None, help="default 10^6 in process, 10^5 with --broker")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--per-sample", type=int, default=4, help="fuzz frames per plant sample (in process)")
    parser.add_argument("--broker", action="store_true", help="over a real UDS broker at full bus load")
    parser.add_argument("--bitrate", type=int, default=500_000, help="bit/s whose full load --broker sends at")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--fuzz-client", metavar="CHANNEL", help=argparse.SUPPRESS)
    parser.add_argument("--rate-hz", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.fuzz_client:
        print(json.dumps(fuzz_client(args.fuzz_client, args.frames, args.seed, args.rate_hz)))
        return
    if args.broker:
        result = run_broker(args.frames or 100_000, args.seed, args.bitrate)
        if args.json:
            from _results import publish  # also writes benchmarks/results/bench_fuzz_broker.json
            publish("bench_fuzz_broker", result)
            return
        print(f"{result['frames']} frames over the broker in {result['fuzz_seconds']:.1f} s "
              f"({result['fuzz_rate_hz']:.0f}/s; full load at {args.bitrate} bit/s: {result['full_load_rate_hz']:.1f}/s), "
              f"{result['samples']} real-time samples: {result['crashes']} crashes (alive after: "
              f"{result['alive_after_fuzz']}), {result['torque_outside_run_applied']} torques applied outside RUN, "
              f"samples at most {result['max_sample_lateness_s'] * 1e3:.1f} ms late ({result['late_samples']} more than "
              f"one period), controller in RUN at "
              f"{result['controller_run_samples']} sample starts ({result['host_resets']} resets and "
              f"{result['host_enables']} enables by the host)")
        for node in ("plant", "controller"):
            print(f"  {node}: accounting {json.dumps(result['accounting'][node])}")
            print(f"  {node}: {json.dumps(result[node])}")
        return
    result = run(args.frames or 1_000_000, args.seed, args.per_sample)
    if args.json:
        from _results import publish  # also writes benchmarks/results/bench_fuzz.json
        publish("bench_fuzz", result)
        return
    print(f"{result['frames']} frames in {result['seconds']:.1f} s ({result['frames_per_s']:.0f}/s): "
          f"{result['crashes']} crashes, {result['torque_outside_run_applied']} torques taken outside RUN, "
          f"accounting {result['accounting']}")
    for node in ("plant", "controller"):
        print(f"  {node}: {json.dumps(result[node])}")


if __name__ == "__main__":
    main()
