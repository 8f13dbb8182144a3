"""Issue 12's attacks over a real bus: a second process-like sender on the UDS broker of a ``hil run``
(and on vcan0 in the VM). On main the torque spoof ran the beam away and the run PASSED; two forged
heartbeats with node_state = 57 made ``hil run`` exit 2 with no summary. The rig is the pytest plugin's
``flexlink_rig`` fixture; the attacker runs alongside the run on the rig's bus. Issue 23 (protocol version 5): the
silenced-controller attack in lock-step, the controller process SIGSTOPped."""

import json
import os
import signal
import time
from pathlib import Path

import can
import pytest

from flexsim.stop_functions import StopSettings
from hil.can.e2e import COUNTER_MODULUS
from hil.can.protocol import Decoder, Encoder, frame_id
from hil.logs.mcap_log import read_run
from hil.logs.report import build_report
from hil.rig.run import node_role


ATTACKED = {"name": "attacked", "controller": "fixed", "duration_s": 3.0, "pass": {"require_converged": False}}


class Attacker:
    """Sends two out-of-range heartbeats, then answers every genuine torque frame with a forged one for
    the same sample (its counter, full torque, RUN): a second sender, on the rig's bus while the run goes on."""

    def __init__(self):
        self.sent = 0

    def __call__(self, bus, stop):
        rogue, torque_id = Encoder(0), frame_id("TorqueCommand")
        bus.set_filters([{"can_id": torque_id, "can_mask": 0x7FF, "extended": False}])
        for counter in (9, 10):
            bus.send(rogue.encode("HeartbeatController", {"node_state": 57, "protocol_version": 4}, counter=counter))
        decoder = Decoder(0, ("TorqueCommand",))
        while not stop.is_set():
            try:
                frame = bus.recv(0.05)
            except can.CanError:  # the run ended and its broker went away
                return
            if frame is None or (genuine := decoder.decode(frame)) is None:
                continue
            bus.send(rogue.encode("TorqueCommand", {"torque_q15": 32767, "controller_state": 2,
                                                    "sample_counter": genuine.signals["sample_counter"]},
                                  counter=genuine.signals["counter"]))
            self.sent += 1


def _assert_detected(result, attacker):
    summary = result.summary
    security = summary["security"]
    assert attacker.sent > 0 and not result.passed
    assert security["conflicting"] >= 1 and summary["watchdog_rearms"] == 0
    assert any(f.startswith("bus attack seen") for f in summary["failures"])
    assert security["out_of_range"] >= 1  # the two heartbeats: decoded raw, counted, no crash
    assert build_report(result.mcap) is not None  # the report reads the attacked MCAP
    torques = [m.data["torque_q15"] for m in read_run(result.mcap).messages["/plant/truth"]]
    limit_q15 = StopSettings().torque_limit_nm / 2.0 * 32768  # the stop's torque limit, Q15 of the 2 N*m plant limit
    assert sum(q == 32767 for q in torques) <= 1  # main: 1,965 of 2,500 at full torque
    assert all(abs(q) <= limit_q15 for q in torques[-10:])  # the plant's own stop drives the hub, not the attacker
    # issue 21: version 3 latched zero torque and the hub coasted; now the plant's SS2 stops it and holds it
    record = summary["stops"][0]
    assert record == json.loads((result.mcap.parent / "plant.json").read_text())["stop_records"][0]
    assert (record["cause"], record["function"]) == ("conflict", "SS2")
    assert record["settled_s"] is not None and record["drift_rad"] < 0.003


@pytest.mark.flexlink(**ATTACKED)
def test_a_torque_spoofer_and_bad_heartbeats_on_the_uds_broker_fail_the_run(flexlink_rig):
    attacker = Attacker()
    _assert_detected(flexlink_rig.run(alongside=attacker), attacker)


@pytest.mark.vcan
@pytest.mark.flexlink(channel="vcan0", **ATTACKED)
def test_a_torque_spoofer_on_vcan0_fails_the_run(flexlink_rig):
    attacker = Attacker()
    _assert_detected(flexlink_rig.run(alongside=attacker), attacker)


SILENCED = {"name": "silenced", "controller": "fixed", "duration_s": 3.0, "timing": "lockstep",
            "pass": {"require_converged": False}}
ATTACK_FROM_SAMPLE = 150
"""The attacker strikes once the loop runs (1.2 s of plant time)."""
ATTACK_SAMPLES = 40


def _controller_pid(run_dir: Path) -> int:
    """The pid of the run's controller process (``hil.rig.run.node_role``, forked or spawned: its stdout is
    ``<run_dir>/controller.log``)."""
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or node_role(int(entry.name)) != "controller":
            continue
        try:
            stdout = os.readlink(entry / "fd" / "1")
        except OSError:
            continue
        if Path(stdout) == (run_dir / "controller.log").resolve():
            return int(entry.name)
    raise AssertionError(f"no controller process of {run_dir}")


class SilencingAttacker:
    """Issue 23 item 4: forces the controller off the bus (SIGSTOP: as silent as bus-off), then answers every
    sample with full torque in RUN, continuing the genuine E2E counter (no conflict to see), and sends forged
    controller heartbeats INIT -> RUN, which re-armed the plant's latch before protocol version 5."""

    def __init__(self, run_dir: Path):
        self.run_dir, self.forged, self.heartbeats, self.stopped = run_dir, 0, 0, False

    def __call__(self, bus, stop):
        rogue, decoder = Encoder(0), Decoder(0, ("TorqueCommand", "HeartbeatController", "PlantTruthAngles"))
        ids = [frame_id(n) for n in ("TorqueCommand", "HeartbeatController", "PlantTruthAngles")]
        bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids])
        pid, answered = None, set()
        try:
            while not stop.is_set() and self.forged < ATTACK_SAMPLES:
                try:
                    frame = bus.recv(0.05)
                except can.CanError:  # the run ended and its broker went away
                    return
                decoded = None if frame is None else decoder.decode(frame)
                if decoded is None:
                    continue
                if decoded.name != "PlantTruthAngles":
                    rogue._rolling[decoded.name] = (decoded.signals["counter"] + 1) % COUNTER_MODULUS  # the genuine next counter
                    if decoded.name == "TorqueCommand":
                        answered.add(decoded.signals["sample_counter"])
                    continue
                sample = decoded.signals["sample_counter"] + 1  # the sample the plant starts next
                if pid is None and sample >= ATTACK_FROM_SAMPLE and "TorqueCommand" in rogue._rolling:
                    pid = _controller_pid(self.run_dir)
                    os.kill(pid, signal.SIGSTOP)
                    self.stopped = True
                    time.sleep(0.1)  # the frames it sent before it stopped reach the bus; the plant waits 0.5 s
                    sample = self._drain(bus, decoder, rogue, answered, sample)
                if pid is None or sample % 65536 in answered:
                    continue
                bus.send(rogue.encode("TorqueCommand", {"torque_q15": 32767, "controller_state": 2,
                                                        "sample_counter": sample % 65536}))
                self.forged += 1
                state = 0 if self.forged % 2 else 2  # INIT, RUN, INIT, ...
                bus.send(rogue.encode("HeartbeatController", {"node_state": state, "protocol_version": 5}))
                self.heartbeats += 1
        finally:
            if pid is not None:
                os.kill(pid, signal.SIGCONT)

    @staticmethod
    def _drain(bus, decoder, rogue, answered, sample):
        """Read what is queued: the genuine counters and answers, and the sample the plant is at now."""
        while (frame := bus.recv(0)) is not None:
            decoded = decoder.decode(frame)
            if decoded is None:
                continue
            if decoded.name == "PlantTruthAngles":
                sample = decoded.signals["sample_counter"] + 1
                continue
            rogue._rolling[decoded.name] = (decoded.signals["counter"] + 1) % COUNTER_MODULUS
            if decoded.name == "TorqueCommand":
                answered.add(decoded.signals["sample_counter"])
        return sample


def _assert_silenced_refused(flexlink_rig):
    attacker = SilencingAttacker(flexlink_rig.out_dir / "run0")
    result = flexlink_rig.run(alongside=attacker)
    summary, plant = result.summary, json.loads((result.mcap.parent / "plant.json").read_text())
    assert attacker.stopped and attacker.forged == ATTACK_SAMPLES and attacker.heartbeats == ATTACK_SAMPLES
    assert not result.passed and any(f.startswith("bus attack seen") for f in summary["failures"])
    assert summary["security"]["torque_unauthenticated"] >= 1 and plant["torque_auth_missing"] >= 1
    assert summary["watchdog_rearms"] == 0  # the forged INIT -> RUN heartbeats re-armed nothing
    torques = [m.data["torque_q15"] for m in read_run(result.mcap).messages["/plant/truth"]]
    assert sum(q == 32767 for q in torques) <= 1  # one sample of forged torque (8 ms) before the stop
    record = plant["stop_records"][0]
    assert (record["cause"], record["function"]) == ("unauthenticated", "SS2")
    limit_q15 = StopSettings().torque_limit_nm / 2.0 * 32768
    assert all(abs(q) <= limit_q15 for q in torques[-10:])  # the plant's own stop drives the hub


@pytest.mark.flexlink(**SILENCED)
def test_the_silenced_controller_attack_over_the_uds_broker_is_refused_counted_and_the_arm_stopped(flexlink_rig):
    """Protocol version 4: with the controller silenced the forged answers were the only ones (nothing
    conflicted) and drove the arm; the forged heartbeats re-armed a latch. Version 5: the plant applies the first
    forged answer, misses its authenticator and stops on its own encoder (SS2), latched; nothing re-arms it."""
    _assert_silenced_refused(flexlink_rig)


@pytest.mark.vcan
@pytest.mark.flexlink(channel="vcan0", **SILENCED)
def test_the_silenced_controller_attack_on_vcan0_is_refused(flexlink_rig):
    _assert_silenced_refused(flexlink_rig)


@pytest.mark.flexlink(**(SILENCED | {"name": "silenced-pil", "controller": "pil"}))
def test_the_silenced_controller_attack_against_the_firmware_image_is_refused(flexlink_rig):
    """The same attack with the controller node the linked image in the emulator (``--controller pil``): the image
    authenticates its torque stream as the Python node does, so the plant stops on the first forged answer."""
    _assert_silenced_refused(flexlink_rig)


@pytest.mark.slow
def test_fuzz_over_the_broker_at_full_bus_load() -> None:
    """benchmarks/bench_fuzz.py --broker, 2,000 frames: a fuzzer client process at 500 kbit/s full load
    (3,703.7 worst-case frames/s) against both cores on real UDS connections in a real-time run. The frames are
    seeded; where they fall among the genuine ones is not. Torque applied outside RUN: a frame not saying RUN that
    set the plant's answer to a non-zero torque (``hil.nodes.fuzz.plant_takes``, ``tests/nodes/test_fuzz.py``)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_fuzz.py"
    spec = importlib.util.spec_from_file_location("bench_fuzz", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert bench.full_load_rate_hz(500_000) == pytest.approx(3703.7, abs=0.1)
    result = bench.run_broker(2_000, seed=3, bitrate_bps=500_000)
    assert result["frames"] == 2_000
    assert result["fuzz_rate_hz"] > 0.9 * result["full_load_rate_hz"]
    assert result["crashes"] == 0 and all(result["alive_after_fuzz"].values()) and result["broker_alive"]
    assert result["torque_outside_run_applied"] == 0
    for node in ("plant", "controller"):
        books = result["accounting"][node]
        assert books["reconciles"], books
        assert books["fuzz_passing_filters"] + books["fuzz_dropped_by_filters"] == 2_000
        assert books["fuzz_passing_filters"] > 0
