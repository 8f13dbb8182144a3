"""The C controller node (flexlink_app.c) against the Python node core (hil.nodes.controller_node), frame for frame.

Both get the same scripted frames at the same times: the host's enable, setpoints, samples as the plant
sends them (SensorFrame, SensorStrain, the sample's SecOcAuth), mode commands (forged, replayed, unknown),
parameter commands, malformed and foreign frames, a sensor fault flag, a bad MAC on a sample, a second
sender, a sensor timeout, the host's reset with the plant-heartbeat resync. After every frame and poll the
frames each node sent (id and 8 bytes: every TorqueCommand, ParamAck, telemetry and heartbeat) must be
identical, and so must the counters both keep. The Python node's step clock is frozen (``clock``), so its
TelemetryTiming.step_time_us is 0 like the host board's (whose clock does not move inside a call).

Also: the on-drive path (``flexlink_app_on_local_sample``) steps the same controller as FixedController,
a blank key page refuses to arm, and ``make image`` links both boards within the flash and RAM goals.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from pathlib import Path

import can
import pytest

from firmware_model.app_host import AppHost, build_app_host
from firmware_model.c_bundle import write_generated
from firmware_model.config import ControllerConfig
from firmware_model.fixed_controller import FixedController
from firmware_model.interface import Measurement
from hil.can.contract import AckRequest, AckResult, ModeCode
from hil.can.protocol import DBC_PATH, Encoder, codec, frame_id
from hil.nodes.controller_node import ControllerNode
from hil.can.secoc import Key, SecOcSender

RAW_KEY = bytes(range(16))
FLEXLINK_APP_SENSOR_TIMEOUT_US = 50_000
"""flexlink_app.h's default sensor timeout (ControllerConfig.sensor_timeout_s, 50 ms)."""
STACK_BYTES = 0x800
"""board/flexlink-m4.ld FLEXLINK_STACK_BYTES."""
PERIOD_US = 8000
SENSOR_TIMEOUT_US = 50_000
CONFIGS = {
    "one gauge": ControllerConfig(),
    "two gauges": ControllerConfig(tip_gain_rad_per_count=(2e-5, -1e-5), strain_offset_counts=(12, -7)),
}

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="no host gcc")


class Senders:
    """The frames the plant (sensor samples, setpoints) and the host (commands) send, with their SecOC senders."""

    def __init__(self, config: ControllerConfig) -> None:
        self.gauges = config.gauge_count
        self.plant = Encoder(0)
        self.plant_secoc = SecOcSender(Key(RAW_KEY))
        self.host = Encoder(0)
        self.host_secoc = SecOcSender(Key(RAW_KEY))

    def sample_frames(self, k: int, now_us: int, *, flags: int = 0, auth_key: Key | None = None) -> list:
        """SensorFrame (+ SensorStrain) of sample k and its SecOcAuth (FV k), as the plant node sends them."""
        encoder_counts = round(400 * math.sin(0.05 * k)) + 3 * k
        strain = [round(900 * math.cos(0.07 * k + g)) for g in range(self.gauges)]
        frames = [self.plant.encode("SensorFrame", {
            "encoder_counts": encoder_counts, "strain_adc_0": strain[0],
            "encoder_fault": flags & 1, "strain_fault": (flags >> 1) & 1}, counter=k % 16, timestamp_s=now_us / 1e6)]
        if self.gauges > 1 and not flags:
            frames.append(self.plant.encode("SensorStrain", {f"strain_adc_{g}": strain[g] for g in range(1, self.gauges)},
                                            counter=k % 16, timestamp_s=now_us / 1e6))
        sender = self.plant_secoc if auth_key is None else SecOcSender(auth_key)
        frames.append(sender.authenticate("SensorFrame", frames, fv=k, timestamp_s=now_us / 1e6))
        return frames


class Pair(Senders):
    """The Python node core and the C node, fed the same frames; every call checks their answers are equal."""

    def __init__(self, config: ControllerConfig, library: Path, key: bytes | None = RAW_KEY) -> None:
        super().__init__(config)
        self.py = ControllerNode(FixedController(config), key=Key(RAW_KEY), sensor_timeout_s=SENSOR_TIMEOUT_US / 1e6,
                                 clock=lambda: 0.0)
        self.c = AppHost(library, key, SENSOR_TIMEOUT_US)
        self.sent: list[tuple[int, bytes]] = []

    def frame(self, frame, now_us: int) -> list[tuple[int, bytes]]:
        py = [(f.arbitration_id, bytes(f.data)) for f in self.py.on_frame(frame, now_us / 1e6)]
        c = self.c.frame(frame.arbitration_id | (0x80000000 if frame.is_extended_id else 0), bytes(frame.data), now_us)
        assert c == py, f"at {now_us} us, frame {frame.arbitration_id:#x} {bytes(frame.data).hex()}"
        self.sent += c
        return c

    def frames(self, frames, now_us: int) -> list[tuple[int, bytes]]:
        return [out for f in frames for out in self.frame(f, now_us)]

    def poll(self, now_us: int) -> list[tuple[int, bytes]]:
        py = [(f.arbitration_id, bytes(f.data)) for f in self.py.poll(now_us / 1e6)]
        c = self.c.poll(now_us)
        assert c == py, f"poll at {now_us} us"
        self.sent += c
        return c

    # -- scripted traffic, fed to both -----------------------------------------------------------------
    def sample(self, k: int, now_us: int, **kwargs) -> list[tuple[int, bytes]]:
        """One sample k at now_us (a Setpoint every 10th), then the periodic work 600 us later."""
        out = []
        if k % 10 == 0:
            setpoint = self.plant.encode("Setpoint", {"tip_setpoint_counts": 250 * ((k // 10) % 3)})
            out += self.frames(self.plant_secoc.secure("Setpoint", setpoint), now_us)
        out += self.frames(self.sample_frames(k, now_us, **kwargs), now_us + 100)
        return out + self.poll(now_us + 600)

    def mode(self, command: int, now_us: int, key: Key | None = None) -> tuple[list, list[tuple[int, bytes]]]:
        """A ModeCommand and its SecOcAuth (MAC under ``key``, default the deployment's): (frames, answers)."""
        frame = self.host.encode("ModeCommand", {"command": int(command)})
        sender = self.host_secoc if key is None else SecOcSender(key)
        frames = [frame, sender.authenticate("ModeCommand", [frame])]
        return frames, self.frames(frames, now_us)

    def param(self, param_id: int, raw: int, now_us: int) -> list[tuple[int, bytes]]:
        frame = self.host.encode("ParamCommand", {"param_id": param_id, "param_value": raw})
        return self.frames(self.host_secoc.secure("ParamCommand", frame), now_us)

    def compare_counters(self) -> None:
        counters = self.py.counters()
        c = self.c.stats()
        names = ["received", "accepted", "foreign", "ignored", "wrong_length", "bad_crc", "repeated", "conflicting",
                 "out_of_order", "lost", "sent", "authenticated", "unauthenticated", "orphaned", "unanswered"]
        assert {n: c[n] for n in names} == {n: counters[n] for n in names}
        stats = self.py.stats
        link = self.py.drive.stats
        assert {n: c[n] for n in ("steps", "sensor_timeouts", "refused", "param_accepted", "param_refused",
                                   "mode_accepted", "mode_refused")} == {
            n: getattr(stats, n) for n in ("steps", "sensor_timeouts", "refused", "param_accepted", "param_refused",
                                           "mode_accepted", "mode_refused")}
        assert {n: c[n] for n in ("incomplete_samples", "sensor_faults", "sensor_conflicts", "sensor_auth_failures",
                                   "resyncs")} == {
            n: getattr(link, n) for n in ("incomplete_samples", "sensor_faults", "sensor_conflicts",
                                          "sensor_auth_failures", "resyncs")}


@pytest.fixture(scope="module", params=list(CONFIGS))
def case(request, tmp_path_factory) -> tuple[ControllerConfig, Path]:
    config = CONFIGS[request.param]
    return config, build_app_host(config, tmp_path_factory.mktemp("app-host"), DBC_PATH)


def decode(name: str, data: bytes) -> dict[str, int]:
    return codec(name).decode(data)


def of(frames, name: str) -> list[dict[str, int]]:
    return [decode(name, d) for i, d in frames if i == frame_id(name)]


def test_scripted_sequence_gives_identical_frames(case) -> None:
    config, library = case
    pair = Pair(config, library)
    t = 0
    assert of(pair.poll(t), "HeartbeatController")[0]["node_state"] == 0  # INIT
    ack = of(pair.mode(ModeCode.ENABLE, t + 1000)[1], "ParamAck")[0]
    assert (ack["request"], ack["param_id"], ack["result"], ack["param_value"]) == (
        AckRequest.MODE_COMMAND, ModeCode.ENABLE, AckResult.ACCEPTED, 2)  # RUN
    pair.poll(t + 1600)
    k = 0
    for k in range(0, 60):
        t = 10_000 + k * PERIOD_US
        out = pair.sample(k, t)
        torque = of(out, "TorqueCommand")
        assert torque[0]["sample_counter"] == k and torque[0]["controller_state"] == 2  # RUN
        assert out[0][0] == frame_id("TorqueCommand")  # the answer first, then the telemetry
        if k == 20:
            pair.mode(ModeCode.LEARNING_OFF, t + 300)
        if k == 25:
            learning_on = pair.mode(ModeCode.LEARNING_ON, t + 300)[0]
        if k == 30:  # forged: a MAC under another key -- no answer, the node stays in RUN
            assert pair.mode(ModeCode.DISABLE, t + 300, key=Key(bytes(16)))[1] == []
        if k == 31:  # replayed: the recorded learning_on and its authenticator
            assert pair.frames(learning_on, t + 300) == []
        if k == 32:
            pair.mode(9, t + 300)  # unknown command: INVALID
        if k == 33:
            pair.mode(ModeCode.RESET_WEIGHTS, t + 300)  # in RUN: REFUSED
        if k == 34:
            assert of(pair.param(1, 2_000_000, t + 300), "ParamAck")[0]["result"] == AckResult.REFUSED  # in RUN
            assert of(pair.param(42, 1, t + 310), "ParamAck")[0]["result"] == AckResult.INVALID
            assert of(pair.param(1, -5, t + 320), "ParamAck")[0]["result"] == AckResult.INVALID
        if k == 36:  # malformed and foreign frames: counted, dropped
            bad = pair.sample_frames(99, t + 300)[0]
            bad.data = bytearray(bad.data)
            bad.data[3] ^= 0x40
            pair.frame(bad, t + 300)
            pair.frame(can.Message(arbitration_id=frame_id("SensorFrame", 3), data=bytes(8), is_extended_id=False), t + 310)
            pair.frame(can.Message(arbitration_id=0x1234567, data=bytes(8), is_extended_id=True), t + 320)
            pair.frame(can.Message(arbitration_id=frame_id("Setpoint"), data=bytes(5), is_extended_id=False), t + 330)
            pair.frame(can.Message(arbitration_id=frame_id("PlantTruthAngles"), data=bytes(8), is_extended_id=False), t + 340)
    stats = pair.c.stats()
    assert stats["unauthenticated"] == 2 and stats["mode_refused"] == 1 and stats["param_refused"] >= 4
    assert stats["bad_crc"] == 1 and stats["foreign"] == 2 and stats["wrong_length"] == 1 and stats["ignored"] == 1

    # a sensor fault flag: not stepped; then a bad MAC on a sample: FAULT and a stop at once
    k += 1
    t = 10_000 + k * PERIOD_US
    assert of(pair.sample(k, t, flags=1), "TorqueCommand") == []
    k += 1
    t = 10_000 + k * PERIOD_US
    out = pair.sample(k, t, auth_key=Key(bytes(16)))
    torque = of(out, "TorqueCommand")
    assert [f["controller_state"] for f in torque] == [2, 3] and torque[1]["stop_request"] == 3  # RUN, then FAULT SS2
    assert torque[1]["fault_code"] == 1

    # the host's reset, the plant heartbeat resyncs the sample counter, enable, samples go on
    pair.mode(ModeCode.RESET, t + 2000)
    k += 5
    t = 10_000 + k * PERIOD_US
    heartbeat = pair.plant.encode("HeartbeatPlant", {"node_state": 2, "protocol_version": 4, "uptime_ms": k * 8})
    pair.frame(heartbeat, t - 200)
    pair.mode(ModeCode.ENABLE, t - 100)
    for k in range(k, k + 12):
        t = 10_000 + k * PERIOD_US
        out = pair.sample(k, t)
        assert of(out, "TorqueCommand")[0]["sample_counter"] == k
    assert pair.c.stats()["resyncs"] == 1

    # the plant stalls: the sensor timeout in RUN -> FAULT, one stop frame
    stop = []
    for i in range(1, 10):
        stop += of(pair.poll(t + 600 + i * PERIOD_US), "TorqueCommand")
    assert [(f["controller_state"], f["stop_request"], f["fault_code"]) for f in stop] == [(3, 3, 1)]
    assert pair.c.stats()["sensor_timeouts"] == 1

    # recovery: reset, enable, samples; then a second sender on the sensor id -> FAULT
    t += 10 * PERIOD_US
    pair.mode(ModeCode.RESET, t)
    pair.mode(ModeCode.ENABLE, t + 100)
    k += 12
    for k in range(k, k + 5):
        t = 10_000 + k * PERIOD_US
        pair.sample(k, t)
    rogue = pair.plant.encode("SensorFrame", {"encoder_counts": 77, "strain_adc_0": 1}, counter=k % 16)
    out = pair.frame(rogue, t + 700)
    assert [f["controller_state"] for f in of(out, "TorqueCommand")] == [3]
    assert pair.c.stats()["sensor_conflicts"] == 1
    pair.mode(ModeCode.DISABLE, t + 800)
    pair.poll(t + 900)
    # a parameter write in INIT/READY: the one documented difference (the MCU does not re-derive gains)
    pair.mode(ModeCode.RESET, t + 1000)
    frame = pair.host.encode("ParamCommand", {"param_id": 1, "param_value": 2_000_000})
    frames = pair.host_secoc.secure("ParamCommand", frame)
    py = [(f.arbitration_id, bytes(f.data)) for g in frames for f in pair.py.on_frame(g, (t + 1100) / 1e6)]
    c = [out for g in frames for out in pair.c.frame(g.arbitration_id, bytes(g.data), t + 1100)]
    assert of(py, "ParamAck")[0]["result"] == AckResult.ACCEPTED and of(c, "ParamAck")[0]["result"] == AckResult.REFUSED
    assert pair.c.stats()["param_not_derivable"] == 1
    pair.py.stats.param_accepted -= 1  # settle the difference before comparing the counters
    pair.py.stats.param_refused += 1
    pair.py.stats.refused += 1
    pair.compare_counters()
    assert len(of(pair.sent, "TelemetryCost")) >= 70 and len(of(pair.sent, "HeartbeatController")) >= 8


def test_telemetry_waits_for_the_samples_authenticator(case) -> None:
    """The periodic work is not due between the torque answer and the sample's SecOcAuth (the I/O loop defers it)."""
    config, library = case
    pair = Pair(config, library)
    pair.poll(0)
    pair.mode(ModeCode.ENABLE, 100)
    frames = pair.sample_frames(0, 1000)
    out = pair.frames(frames[:-1], 1000)
    assert of(out, "TorqueCommand") and not pair.c.poll_due()
    pair.frame(frames[-1], 1100)
    assert pair.c.poll_due()
    assert of(pair.poll(1600), "TelemetryStatus")[0]["controller_state"] == 2


def test_a_mode_command_before_the_poll_gets_the_steps_telemetry_first(case) -> None:
    """The host's disable handled before the periodic work (the end of a lock-step run: the host disables on the plant's
    last sample while the node's I/O loop still defers its poll; on main the Python node's telemetry of that step then
    said READY, the image's RUN): the step's telemetry goes out first and reports the state the step left."""
    config, library = case
    pair = Pair(config, library)
    pair.poll(0)
    pair.mode(ModeCode.ENABLE, 100)
    assert of(pair.frames(pair.sample_frames(0, 1000), 1000), "TelemetryStatus") == []  # it waits for the poll
    out = pair.mode(ModeCode.DISABLE, 1200)[1]
    names = ("TelemetryCost", "TelemetryStatus", "TelemetryTiming", "ParamAck")
    assert [i for i, _ in out] == [frame_id(n) for n in names]
    assert of(out, "TelemetryStatus")[0]["controller_state"] == 2 and of(out, "ParamAck")[0]["param_value"] == 1  # RUN, READY
    assert of(pair.poll(1600), "TelemetryStatus") == []  # sent once


def test_a_stalled_plants_recovery_answers_the_stop_named_sample_with_the_stop(case) -> None:
    """The plant stalls after sample 4: the sensor timeout's stop and the host's reset's both name sample 5 (no sample
    came in between), the enable follows, the plant's heartbeat resyncs, then sample 5 comes late: both nodes send it
    no TorqueCommand in RUN either (the plant may have taken a stop as its answer: a RUN answer would be a second
    sender there), and sample 6 gets its RUN answer."""
    config, library = case
    pair = Pair(config, library)
    pair.poll(0)
    pair.mode(ModeCode.ENABLE, 100)
    for k in range(5):
        pair.sample(k, 1000 + k * PERIOD_US)
    stops = []
    for i in range(1, 10):
        stops += of(pair.poll(1000 + 4 * PERIOD_US + 600 + i * PERIOD_US), "TorqueCommand")
    t = 1000 + 14 * PERIOD_US
    stops += of(pair.mode(ModeCode.RESET, t)[1], "TorqueCommand")
    pair.mode(ModeCode.ENABLE, t + 100)
    assert [(f["sample_counter"], f["controller_state"], f["stop_request"]) for f in stops] == [(5, 3, 3), (5, 1, 3)]
    heartbeat = pair.plant.encode("HeartbeatPlant", {"node_state": 2, "protocol_version": 4, "uptime_ms": 5 * 8})
    pair.frame(heartbeat, t + 200)
    assert of(pair.sample(5, t + 300), "TorqueCommand") == []
    answer = of(pair.sample(6, t + 300 + PERIOD_US), "TorqueCommand")
    assert [(f["sample_counter"], f["controller_state"]) for f in answer] == [(6, 2)]
    pair.compare_counters()


def test_blank_key_page_refuses_to_arm(case) -> None:
    config, library = case
    node = AppHost(library, None, SENSOR_TIMEOUT_US)
    host, secoc = Encoder(0), SecOcSender(Key(b"\xff" * 16))
    mode = host.encode("ModeCommand", {"command": int(ModeCode.ENABLE)})
    out = [o for f in secoc.secure("ModeCommand", mode) for o in node.frame(f.arbitration_id, bytes(f.data), 10)]
    ack = of(out, "ParamAck")[0]
    assert node.stats()["key_provisioned"] == 0
    assert (ack["result"], ack["param_value"]) == (AckResult.REFUSED, 0)  # authenticated, but still INIT


def test_on_drive_samples_step_the_fixed_controller(case) -> None:
    """flexlink_app_on_local_sample (the on-drive board's path) gives the FixedController's torque, sample by sample."""
    config, library = case
    _on_drive_equals_fixed_controller(config, library, encoder_zero_counts=0)


def test_the_calibrations_encoder_zero_is_subtracted_before_the_step(tmp_path_factory) -> None:
    """A bundle exported with a calibration's encoder zero (flexctl_params.h) steps on counts - zero, as the
    Python node does (DriveLink.encoder_zero_counts)."""
    config = CONFIGS[next(iter(CONFIGS))]
    library = build_app_host(config, tmp_path_factory.mktemp("app-host-zero"), DBC_PATH, encoder_zero_counts=-1234)
    _on_drive_equals_fixed_controller(config, library, encoder_zero_counts=-1234)


def _on_drive_equals_fixed_controller(config, library, encoder_zero_counts: int) -> None:
    node = AppHost(library, RAW_KEY, SENSOR_TIMEOUT_US)
    reference = FixedController(config)
    host, secoc = Encoder(0), SecOcSender(Key(RAW_KEY))
    mode = host.encode("ModeCommand", {"command": int(ModeCode.ENABLE)})
    for f in secoc.secure("ModeCommand", mode):
        node.frame(f.arbitration_id, bytes(f.data), 0)
    reference.enable()
    for k in range(200):
        encoder = round(600 * math.sin(0.03 * k))
        strain = [round(700 * math.cos(0.05 * k + g)) for g in range(config.gauge_count)]
        out = node.local_sample(encoder, strain + [0] * (4 - len(strain)), fresh=True, now_us=(k + 1) * PERIOD_US)
        command = reference.step(Measurement(encoder_counts=encoder - encoder_zero_counts, strain_adc=tuple(strain),
                                             setpoint_counts=0))
        sent = of(out, "TorqueCommand")[0]
        assert (sent["torque_q15"], sent["sample_counter"], node.torque_q15) == (command.torque_q15, k, command.torque_q15)
    out = node.local_sample(0, [0] * 4, fresh=False, now_us=201 * PERIOD_US)
    assert of(out, "TorqueCommand") == [] and node.stats()["sensor_faults"] == 1


# -- the linked image ---------------------------------------------------------------------------------------

FLASH_GOAL_BYTES = 64 * 1024
RAM_GOAL_BYTES = 8 * 1024


def section_sizes(elf: Path) -> dict[str, tuple[int, int]]:
    """``name -> (address, size)`` of the allocated sections (``arm-none-eabi-objdump -h``)."""
    out = subprocess.run(["arm-none-eabi-objdump", "-h", str(elf)], check=True, capture_output=True, text=True).stdout
    rows = re.findall(r"^\s*\d+\s+(\S+)\s+([0-9a-f]+)\s+([0-9a-f]+)", out, re.M)
    return {name: (int(vma, 16), int(size, 16)) for name, size, vma in rows}


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc not installed")
def test_make_image_links_both_boards_within_the_goals(tmp_path: Path) -> None:
    write_generated(tmp_path, ControllerConfig(), None, DBC_PATH)
    for board, name in (("hil", "flexlink-m4"), ("drive", "flexlink-m4-drive")):
        run = subprocess.run(["nice", "make", "-C", str(tmp_path), "-s", "image", f"BOARD={board}"],
                             capture_output=True, text=True)
        assert run.returncode == 0, run.stderr
        elf, map_file = tmp_path / "build" / f"{name}.elf", tmp_path / "build" / f"{name}.map"
        assert elf.is_file() and map_file.is_file()
        sections = section_sizes(elf)
        assert sections[".isr_vector"][0] == 0x08000000
        flash = sections[".isr_vector"][1] + sections[".text"][1] + sections[".data"][1]
        ram = sections[".data"][1] + sections[".bss"][1] + sections[".stack"][1]
        assert sections[".stack"][0] + sections[".stack"][1] == 0x20020000  # the stack at the top of RAM
        assert flash <= FLASH_GOAL_BYTES and ram <= RAM_GOAL_BYTES, (board, flash, ram)
        text = map_file.read_text()
        assert "flexctl_tanh_values_q30" in text and "_stack_bottom" in text
        undefined = subprocess.run(["arm-none-eabi-nm", "-u", str(elf)], capture_output=True, text=True).stdout
        assert undefined.strip() == ""
        symbols = subprocess.run(["arm-none-eabi-nm", str(elf)], capture_output=True, text=True).stdout
        assert not re.search(r"\b(malloc|free|__aeabi_[fd]\w*)\b", symbols)


# -- the image in the emulator: boots, and answers as the host build does --------------------------------------

class EmuCan:
    """EMUCAN of board/emu_board.h: an RX FIFO the test fills, TX frames collected; and the TIMEBASE."""

    name, base, size, wait_function = "emucan", 0x40006400, 0x400, "emucan"

    def __init__(self) -> None:
        self.rx: list[tuple[int, bytes]] = []
        self.tx: list[tuple[int, bytes]] = []
        self._tx = {0x20: 0, 0x24: 0, 0x28: 0, 0x2C: 0}

    def read(self, offset: int, size: int) -> int:
        head = self.rx[0] if self.rx else (0, bytes(8))
        return {0x00: len(self.rx), 0x04: head[0], 0x08: len(head[1]),
                0x0C: int.from_bytes(head[1][:4].ljust(4, b"\0"), "little"),
                0x10: int.from_bytes(head[1][4:8].ljust(4, b"\0"), "little"), 0x18: 0, 0x34: 3}.get(offset, 0)

    def write(self, offset: int, size: int, value: int) -> None:
        if offset == 0x14 and self.rx:
            self.rx.pop(0)
        elif offset in self._tx:
            self._tx[offset] = value
        elif offset == 0x30:
            data = (self._tx[0x28].to_bytes(4, "little") + self._tx[0x2C].to_bytes(4, "little"))[: self._tx[0x24]]
            self.tx.append((self._tx[0x20], data))

    def take_wait_cycles(self) -> int:
        return 0


class TimeBase:
    name, base, size, wait_function = "timebase", 0x40000000, 0x400, "timebase"

    def __init__(self) -> None:
        self.now_us = 0

    def read(self, offset: int, size: int) -> int:
        return self.now_us & 0xFFFFFFFF

    def write(self, offset: int, size: int, value: int) -> None:
        pass

    def take_wait_cycles(self) -> int:
        return 0


def load_by_physical_address(core, elf: Path) -> None:
    """Write every PT_LOAD segment at its physical (load) address, as a flash programmer does: ``CortexM`` writes
    sections at their run addresses, so .data's initial values would be missing from flash, where
    Reset_Handler copies them from."""
    from elftools.elf.elffile import ELFFile

    with open(elf, "rb") as f:
        for segment in ELFFile(f).iter_segments():
            if segment["p_type"] == "PT_LOAD" and segment["p_filesz"]:
                core.write(segment["p_paddr"], segment.data()[: segment["p_filesz"]])


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc not installed")
def test_image_boots_and_answers_like_the_host_build(tmp_path: Path, tmp_path_factory) -> None:
    """The HIL image in unicorn (the existing cortex_m emulator, the peripherals of emu_board.h as MMIO): boots
    to the wfi with .data copied and the stack painted, and every CAN_RX_IRQHandler answers with the frames of
    the host build fed the same bursts (enable, 40 samples with learning, mode commands)."""
    from firmware_model.cortex_m.emulator import CortexM
    from firmware_model.cortex_m.memory_map import MemoryMap, memory_regions

    config = ControllerConfig()
    write_generated(tmp_path, config, None, DBC_PATH)
    run = subprocess.run(["nice", "make", "-C", str(tmp_path), "-s", "image"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    can_bus, clock = EmuCan(), TimeBase()
    regions = memory_regions(tmp_path / "board" / "flexlink-m4.ld")
    core = CortexM(tmp_path / "build" / "flexlink-m4.elf", "cortex-m4", MemoryMap(regions, [can_bus, clock]),
                   halt="hal_wait_for_interrupt")
    load_by_physical_address(core, tmp_path / "build" / "flexlink-m4.elf")
    core.write(0x0807F000, RAW_KEY)
    core.call("Reset_Handler")  # returns when the PC reaches the wfi of hal_wait_for_interrupt
    top = 0x20020000  # _stack_top: the top of RAM (linker symbols without a type are not in core.symbols)
    bottom = top - STACK_BYTES
    assert core.read(bottom, 4) == b"\xa5" * 4
    assert core.i32("flexlink_app_config") == FLEXLINK_APP_SENSOR_TIMEOUT_US
    host = AppHost(build_app_host(config, tmp_path_factory.mktemp("app-host"), DBC_PATH), RAW_KEY, 50_000)
    core.write(core.address("flexlink_app_config"), (50_000).to_bytes(4, "little"))

    def burst(frames, now_us: int) -> None:
        expected = [out for f in frames for out in host.frame(f.arbitration_id, bytes(f.data), now_us)]
        if host.poll_due():
            expected += host.poll(now_us)
        can_bus.rx = [(f.arbitration_id, bytes(f.data)) for f in frames]
        clock.now_us = now_us
        core.profiled_call("CAN_RX_IRQHandler")
        assert can_bus.tx == expected, f"at {now_us} us"
        can_bus.tx = []

    pair = Senders(config)
    clock.now_us = 0
    core.call("CONTROL_TIMER_IRQHandler")
    assert of(can_bus.tx, "HeartbeatController") and can_bus.tx == host.poll(0)
    can_bus.tx = []
    mode = pair.host.encode("ModeCommand", {"command": int(ModeCode.ENABLE)})
    burst(pair.host_secoc.secure("ModeCommand", mode), 500)
    for k in range(40):
        t = 1000 + k * PERIOD_US
        frames = pair.sample_frames(k, t)
        if k % 10 == 0:
            setpoint = pair.plant.encode("Setpoint", {"tip_setpoint_counts": 300 * (k // 10)})
            frames = pair.plant_secoc.secure("Setpoint", setpoint) + frames
        burst(frames, t)
        if k == 20:
            mode = pair.host.encode("ModeCommand", {"command": int(ModeCode.LEARNING_OFF)})
            burst(pair.host_secoc.secure("ModeCommand", mode), t + 300)
    assert host.stats()["steps"] == 40
    stack_used = top - next(a for a in range(bottom, top, 4) if core.read(a, 4) != b"\xa5" * 4)
    assert 0 < stack_used <= 1024, stack_used  # the stack goal of issue 23


class DriveSensors:
    """The on-drive board's ENCODER (CNT) and ADC (DATA[0..3], READY, TORQUE_Q15) of emu_board.h, one device per base."""

    wait_function = "sensors"
    size = 0x400

    def __init__(self, name: str, base: int) -> None:
        self.name, self.base = name, base
        self.registers: dict[int, int] = {}
        self.written: dict[int, int] = {}

    def read(self, offset: int, size: int) -> int:
        return self.registers.get(offset, 0) & 0xFFFFFFFF

    def write(self, offset: int, size: int, value: int) -> None:
        self.written[offset] = value

    def take_wait_cycles(self) -> int:
        return 0


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="arm-none-eabi-gcc not installed")
def test_drive_image_steps_on_the_control_timer(tmp_path: Path, tmp_path_factory) -> None:
    """The on-drive image in unicorn: every CONTROL_TIMER_IRQHandler reads CNT and the ADC, writes TORQUE_Q15 and
    sends the frames of the host build's on-drive path; a stale conversion (READY 0) is not stepped."""
    from firmware_model.cortex_m.emulator import CortexM
    from firmware_model.cortex_m.memory_map import MemoryMap, memory_regions

    config = CONFIGS["two gauges"]
    write_generated(tmp_path, config, None, DBC_PATH)
    run = subprocess.run(["nice", "make", "-C", str(tmp_path), "-s", "image", "BOARD=drive"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    elf = tmp_path / "build" / "flexlink-m4-drive.elf"
    can_bus, clock = EmuCan(), TimeBase()
    encoder, adc = DriveSensors("encoder", 0x40012C00), DriveSensors("adc", 0x50000000)
    core = CortexM(elf, "cortex-m4", MemoryMap(memory_regions(tmp_path / "board" / "flexlink-m4.ld"),
                                               [can_bus, clock, encoder, adc]), halt="hal_wait_for_interrupt")
    load_by_physical_address(core, elf)
    core.write(0x0807F000, RAW_KEY)
    core.call("Reset_Handler")
    host = AppHost(build_app_host(config, tmp_path_factory.mktemp("app-host"), DBC_PATH), RAW_KEY, SENSOR_TIMEOUT_US)
    sender, secoc = Encoder(0), SecOcSender(Key(RAW_KEY))
    mode = sender.encode("ModeCommand", {"command": int(ModeCode.ENABLE)})
    frames = secoc.secure("ModeCommand", mode)
    expected = [out for f in frames for out in host.frame(f.arbitration_id, bytes(f.data), 100)]
    can_bus.rx, clock.now_us = [(f.arbitration_id, bytes(f.data)) for f in frames], 100
    core.call("CAN_RX_IRQHandler")
    assert can_bus.tx == expected and of(expected, "ParamAck")[0]["result"] == AckResult.ACCEPTED
    can_bus.tx = []
    torques = []
    for k in range(60):
        t = (k + 1) * PERIOD_US
        counts = round(500 * math.sin(0.04 * k)) - 300  # mostly negative: CNT is a signed 32-bit count
        strain = [round(800 * math.cos(0.06 * k + g)) for g in range(4)]
        fresh = k != 30
        encoder.registers[0x00] = counts
        for g in range(4):
            adc.registers[4 * g] = strain[g]  # sign-extended 16-bit reading
        adc.registers[0x10] = int(fresh)
        clock.now_us = t
        core.call("CONTROL_TIMER_IRQHandler")
        expected = host.local_sample(counts, strain, fresh, t) + host.poll(t)
        assert can_bus.tx == expected, f"period {k}"
        can_bus.tx = []
        if fresh:
            torque = int.from_bytes(adc.written[0x20].to_bytes(4, "little")[:2], "little", signed=True)
            assert torque == host.torque_q15
            torques.append(torque)
    assert len(set(torques)) > 10 and host.stats()["sensor_faults"] == 1


def test_mutated_traffic_gives_identical_frames(case) -> None:
    """Seeded random traffic: valid samples and commands, some dropped, repeated, reordered, bit-flipped, truncated,
    or sent under another node id; the C node answers every frame and poll as the Python node does (no crash)."""
    import random

    config, library = case
    rng = random.Random(23)
    pair = Pair(config, library)
    pair.poll(0)
    pair.mode(ModeCode.ENABLE, 100)
    recent: list = []
    stalled_us = 0
    for k in range(300):
        t = 1000 + k * PERIOD_US + stalled_us
        frames = pair.sample_frames(k, t)
        if rng.random() < 0.05:
            command = rng.choice([ModeCode.ENABLE, ModeCode.LEARNING_ON, ModeCode.LEARNING_OFF, ModeCode.RESET,
                                  ModeCode.RESET_WEIGHTS, ModeCode.DISABLE])
            mode = pair.host.encode("ModeCommand", {"command": int(command)})
            frames = pair.host_secoc.secure("ModeCommand", mode) + frames
        mutated = []
        for f in frames:
            roll = rng.random()
            if roll < 0.03:
                continue  # lost
            f = can.Message(arbitration_id=f.arbitration_id, data=bytes(f.data), is_extended_id=False)
            if roll < 0.06:
                data = bytearray(f.data)
                data[rng.randrange(8)] ^= 1 << rng.randrange(8)
                f.data = data
            elif roll < 0.08:
                f.data = bytes(f.data)[: rng.randrange(8)]
            elif roll < 0.10:
                f.arbitration_id = (f.arbitration_id & 0x7F8) | rng.randrange(1, 8)
            elif roll < 0.13 and recent:
                mutated.append(rng.choice(recent))  # an old frame again (replay)
            mutated.append(f)
        if rng.random() < 0.05:
            rng.shuffle(mutated)
        recent = (recent + mutated)[-20:]
        pair.frames(mutated, t)
        pair.poll(t + 600)
        if k % 25 == 24 and pair.c.stats()["state"] == 3:  # the host recovers a FAULT: reset, enable
            pair.mode(ModeCode.RESET, t + 700)
            pair.frame(pair.plant.encode("HeartbeatPlant", {"node_state": 2, "protocol_version": 4,
                                                            "uptime_ms": (k + 1) * 8}), t + 750)
            pair.mode(ModeCode.ENABLE, t + 800)
        if rng.random() < 0.03:  # the plant stalls long enough for the sensor timeout
            stalled_us += 8 * PERIOD_US
            pair.poll(t + 600 + 7 * PERIOD_US)
    pair.compare_counters()
    stats = pair.c.stats()
    assert stats["steps"] > 100 and stats["bad_crc"] > 0 and stats["wrong_length"] > 0 and stats["foreign"] > 0
