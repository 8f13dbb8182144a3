"""The processor-in-the-loop controller node: the linked firmware image on the emulated board, as a node on the bus.

``PilNode`` is the pure core (frames in, frames out, time passed in) with ``ControllerNode``'s surface for
the I/O loop (``controller_node.run_controller``): the image (``firmware_model.cortex_m.image_runner``)
does everything the Python node does, the node only bridges the bus to the board (``/work/EMU_BOARD.md``):

- ``on_frame``: a frame the receive filters passed goes into the EMUCAN RX FIFO and raises IRQ 0
  (``CAN_RX_IRQHandler``); the frames the image sends in that interrupt go to the bus at once, in order;
- ``poll``: raises the HIL board's idle tick (IRQ 1, the periodic work: sensor timeout, deferred
  telemetry, heartbeat) when its vector holds a handler; after boot the node writes its sensor timeout
  into the image's ``flexlink_app_config`` (lock-step: ``LOCKSTEP_SENSOR_TIMEOUT_S``, as the Python node);
- NOW_US: in real time the host's monotonic clock since the node started; in lock-step the plant's
  simulated time as ``SampleClock`` keeps it (one period per SensorFrame, plus stalls beyond
  ``LOCKSTEP_SENSOR_TIMEOUT_S``), so a lock-step run is deterministic.

``PilBudgets`` collects every interrupt's instructions, modelled cycles and host time. A *sample* is the
image's work for one plant sample, from its SensorFrame interrupt to the next one: the interrupts of the
sample's frames (SensorFrame, SensorStrain, their SecOcAuth: receive, checks, SecOC verify, step, TorqueCommand)
and every interrupt that sent frames (telemetry, heartbeat); host commands and idle ticks that sent nothing
are left out, so in lock-step the figure does not depend on when the host's frames or the wall-clock polls
fell. ``isr_cycles_*`` and ``isr_instructions_max`` are per sample, over samples the image answered with a
TorqueCommand; ``control_isr_cycles_max`` is the one
interrupt that sent the TorqueCommand. The node decodes what the image sends (``Decoder``) for its
report: state and fault code of the last TorqueCommand, sensor timeouts; what the image receives is also
checked by the protocol ``Decoder`` (E2E, length), so the report's frame counters mean what the Python
node's mean.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from firmware_model.app_host import STATS_FIELDS
from firmware_model.config import ControllerConfig
from firmware_model.cortex_m.board import CanFrame
from firmware_model.cortex_m.image_runner import (
    CLOCK_HZ,
    IRQ_CAN_RX,
    IRQ_CONTROL_TIMER,
    ImageRunner,
    ImageSizes,
    IsrRecord,
    board_has_crc_unit,
    build_image,
)
from firmware_model.weights import Weights
from hil.can.contract import FaultCode, NodeState
from hil.can.protocol import DBC_PATH, DecodedFrame, Decoder, frame_id, messages_between, receive_filters
from hil.can.secoc import AUTH_MESSAGE, SECURED_NAMES
from hil.nodes.controller_node import HOST_MESSAGES, LOCKSTEP_SENSOR_TIMEOUT_S
from hil.nodes.drives.flexlink import SENSOR_MESSAGE, STRAIN_MESSAGE, FlexlinkLink

IRQ_IDLE_TICK = IRQ_CONTROL_TIMER
"""The HIL board's idle tick (``emu_board.h``: irq 1 runs the periodic work when no frame comes)."""
SAMPLE_MESSAGES = (SENSOR_MESSAGE, STRAIN_MESSAGE)
TORQUE_MESSAGE = "TorqueCommand"
IMAGE_MESSAGES = tuple(dict.fromkeys(messages_between("Controller", "Host") + messages_between("Controller", "Plant")))
"""What the image sends (decoded for the node's report)."""


class SampleClock:
    """Lock-step NOW_US [µs]: ``period_s`` per SensorFrame, plus the wall time of every gap between samples
    longer than ``stall_s`` (and the wall time before the first sample), so a stalled plant still trips the
    image's sensor timeout while a normal run sees the plant's simulated time exactly."""

    def __init__(self, period_s: float, stall_s: float = LOCKSTEP_SENSOR_TIMEOUT_S,
                 wall_s: Callable[[], float] = time.monotonic) -> None:
        self.period_us = round(period_s * 1e6)
        self.stall_s = stall_s
        self._wall_s = wall_s
        self._samples = 0
        self._offset_us = 0
        self._last_wall_s = wall_s()

    def _gap_us(self) -> int:
        gap_s = self._wall_s() - self._last_wall_s
        return round(gap_s * 1e6) if self._samples == 0 or gap_s > self.stall_s else 0

    def now_us(self) -> int:
        """The simulated time now [µs]."""
        return self._samples * self.period_us + self._offset_us + self._gap_us()

    def on_sample(self) -> int:
        """A SensorFrame arrived: one period on (a stall before it kept); returns the new time [µs]."""
        self._offset_us += self._gap_us()
        self._samples += 1
        self._last_wall_s = self._wall_s()
        return self.now_us()


@dataclass
class PilBudgets:
    """Per-interrupt and per-sample figures of the image (see module docstring)."""

    sizes: ImageSizes | None = None
    isr_host_s: list[float] = field(default_factory=list)
    isr_cycles_all_max: int = 0
    sample_cycles: list[int] = field(default_factory=list)
    sample_instructions: list[int] = field(default_factory=list)
    sample_host_s: list[float] = field(default_factory=list)
    control_isr_cycles: list[int] = field(default_factory=list)
    _open: list[IsrRecord] = field(default_factory=list)
    _answered: bool = False

    def add(self, record: IsrRecord, starts_sample: bool, answers: bool, sample_work: bool = True) -> None:
        """One interrupt; ``starts_sample``: raised for a SensorFrame; ``answers``: it sent a TorqueCommand;
        ``sample_work``: it handled one of the sample's frames or sent frames (else, e.g. an idle tick that sent
        nothing or a host command, it counts per interrupt only)."""
        if starts_sample:
            self.close_sample()
        if sample_work or answers:
            self._open.append(record)
        self.isr_host_s.append(record.host_s)
        self.isr_cycles_all_max = max(self.isr_cycles_all_max, record.cycles)
        if answers:
            self._answered = True
            self.control_isr_cycles.append(record.cycles)

    def close_sample(self) -> None:
        """End the open sample (kept when the image answered it)."""
        if self._open and self._answered:
            self.sample_cycles.append(sum(r.cycles for r in self._open))
            self.sample_instructions.append(sum(r.instructions for r in self._open))
            self.sample_host_s.append(sum(r.host_s for r in self._open))
        self._open, self._answered = [], False

    def as_dict(self, stack_bytes: int) -> dict[str, object]:
        """The budget keys (``bench_pil.py --json``, the run summary's ``pil``); cycles at ``clock_hz``."""
        self.close_sample()

        def p99(values: list[float]) -> float | None:
            return float(np.percentile(values, 99)) if values else None

        def top(values: list[int]) -> int | None:
            return max(values) if values else None

        host_p50 = float(np.percentile(self.isr_host_s, 50)) if self.isr_host_s else None
        host_p99 = p99(self.isr_host_s)
        sample_host_p99 = p99(self.sample_host_s)
        return {
            "clock_hz": CLOCK_HZ,
            "samples": len(self.sample_cycles),
            "interrupts": len(self.isr_host_s),
            "isr_cycles_max": top(self.sample_cycles),
            "isr_cycles_p99": p99(self.sample_cycles),
            "isr_instructions_max": top(self.sample_instructions),
            "control_isr_cycles_max": top(self.control_isr_cycles),
            "any_isr_cycles_max": self.isr_cycles_all_max,
            "stack_bytes": stack_bytes,
            "ram_bytes": None if self.sizes is None else self.sizes.ram_bytes,
            "flash_bytes": None if self.sizes is None else self.sizes.flash_bytes,
            "host_us_per_isr_p50": None if host_p50 is None else host_p50 * 1e6,
            "host_us_per_isr_p99": None if host_p99 is None else host_p99 * 1e6,
            "host_us_per_sample_p99": None if sample_host_p99 is None else sample_host_p99 * 1e6,
        }


@dataclass
class PilNodeStats:
    """What the bridge saw: frames in and out, the image's answers, loop gaps (as ``ControllerNodeStats``)."""

    frames_in: int = 0
    frames_out: int = 0
    dropped_in: int = 0  # remote/error frames, frames over 8 bytes, or a full RX FIFO
    steps: int = 0       # TorqueCommands the image sent
    sensor_timeouts: int = 0
    harness_overruns: int = 0
    worst_gap_s: float = 0.0


class PilNode:
    """The image as the controller node (see module docstring); ``runner`` not yet booted."""

    CONFIG_SYMBOL = "flexlink_app_config"
    STATS_SYMBOL = "flexlink_app_stats"

    def __init__(self, runner: ImageRunner, period_s: float, node_id: int = 0, *, lockstep: bool,
                 sensor_timeout_s: float, sizes: ImageSizes | None = None,
                 wall_s: Callable[[], float] = time.monotonic) -> None:
        self.runner = runner
        self.period_s = period_s
        self.node_id = node_id
        self.sensor_timeout_s = sensor_timeout_s
        self.stats = PilNodeStats()
        self.budgets = PilBudgets(sizes)
        self._clock = SampleClock(period_s, wall_s=wall_s) if lockstep else None
        self._wall_s = wall_s
        self._start_wall_s = wall_s()
        self._sensor_id = frame_id(SENSOR_MESSAGE, node_id)
        self._torque_id = frame_id(TORQUE_MESSAGE, node_id)
        self._decoder = Decoder(node_id, IMAGE_MESSAGES)
        self._bus_checks = Decoder(node_id, HOST_MESSAGES + FlexlinkLink.messages)
        """The protocol checks (E2E, length) on what the image receives, counted as the Python node counts
        them: the image's own counters live in its RAM, not on the bus."""
        self.accepts = HOST_MESSAGES + FlexlinkLink.messages
        self._answered_state = NodeState.INIT
        self.fault_code = FaultCode.NONE
        self._tick = runner.has_handler(IRQ_IDLE_TICK)
        self._unsent = self._to_bus(runner.boot(), 0.0)
        if runner.has_symbol(self.CONFIG_SYMBOL):
            runner.write_u32(self.CONFIG_SYMBOL, round(sensor_timeout_s * 1e6))  # sensor_timeout_us

    @property
    def state(self) -> NodeState:
        """The image's controller state (``flexlink_app_stats.state``; else that of its last TorqueCommand)."""
        image = self.image_stats()
        return NodeState(image["state"]) if "state" in image else self._answered_state

    def receive_filters(self) -> list[dict[str, int | bool]]:
        """The host's messages and the flexlink sensor frames (the image reads what the Python node reads)."""
        return receive_filters(HOST_MESSAGES + FlexlinkLink.messages, self.node_id)

    def poll_due_s(self) -> float | None:
        """No periodic frame of a drive link to wake for."""
        return None

    def _set_now(self, starts_sample: bool) -> None:
        timebase = self.runner.board.timebase
        if self._clock is None:
            timebase.now_us = round((self._wall_s() - self._start_wall_s) * 1e6)
        else:
            timebase.now_us = self._clock.on_sample() if starts_sample else self._clock.now_us()

    def on_frame(self, frame: can.Message, now_s: float) -> list[can.Message]:
        """Deliver ``frame`` to the image (RX FIFO + IRQ 0); the frames it sent, to go out at once."""
        if frame.is_remote_frame or frame.is_error_frame or len(frame.data) > 8:
            self.stats.dropped_in += 1
            return []
        sample_frame = self._is_sample_frame(self._bus_checks.decode(frame, now_s))
        starts_sample = frame.arbitration_id == self._sensor_id and not frame.is_extended_id
        self._set_now(starts_sample)
        if not self.runner.board.can.push(CanFrame(frame.arbitration_id, frame.is_extended_id, bytes(frame.data))):
            self.stats.dropped_in += 1
            return []
        self.stats.frames_in += 1
        return self._raise(IRQ_CAN_RX, starts_sample, now_s, sample_frame)

    answer = on_frame
    """The I/O loop's name for ``on_frame`` (``controller_node.LoopNode``): the image sends what it sends at once."""

    def follow_up(self, now_s: float) -> list[can.Message]:
        """Nothing: every frame the image sent on a frame went out with ``answer``."""
        return []

    def poll(self, now_s: float) -> list[can.Message]:
        """The image's periodic work (TICK), and the frames it sent at boot the first time."""
        frames, self._unsent = self._unsent, []
        if self._tick:
            self._set_now(False)
            frames += self._raise(IRQ_IDLE_TICK, False, now_s)
        return frames

    def _raise(self, irq: int, starts_sample: bool, now_s: float, sample_frame: bool = False) -> list[can.Message]:
        record = self.runner.irq(irq)
        out = self._to_bus(record.sent, now_s)
        answers = any(m.arbitration_id == self._torque_id for m in out)
        self.budgets.add(record, starts_sample, answers, sample_frame or bool(out))
        return out

    def _is_sample_frame(self, decoded: DecodedFrame | None) -> bool:
        """A sensor frame of the sample or its authenticator (not a host command's, not the plant's heartbeat)."""
        if decoded is None:
            return False
        if decoded.name == AUTH_MESSAGE:
            return SECURED_NAMES.get(int(decoded.signals["secured_message"])) in SAMPLE_MESSAGES
        return decoded.name in SAMPLE_MESSAGES

    def _to_bus(self, frames: tuple[CanFrame, ...], now_s: float) -> list[can.Message]:
        out = []
        for f in frames:
            message = can.Message(arbitration_id=f.can_id, is_extended_id=f.extended, data=f.data, timestamp=now_s)
            self._observe(message, now_s)
            out.append(message)
        self.stats.frames_out += len(out)
        return out

    def _observe(self, message: can.Message, now_s: float) -> None:
        """Follow the image's state from its own TorqueCommands (for the report)."""
        decoded = self._decoder.decode(message, now_s)
        if decoded is None or decoded.name != TORQUE_MESSAGE:
            return
        self.stats.steps += 1
        state = NodeState(int(decoded.signals["controller_state"]))
        fault = FaultCode(int(decoded.signals["fault_code"]))
        if state == NodeState.FAULT and fault == FaultCode.SENSOR_TIMEOUT and self.fault_code != fault:
            self.stats.sensor_timeouts += 1
        self._answered_state, self.fault_code = state, fault

    def note_gap(self, gap_s: float) -> None:
        """The I/O loop did not run for ``gap_s`` [s] (``ControllerNode.note_gap``)."""
        self.stats.worst_gap_s = max(self.stats.worst_gap_s, gap_s)
        if gap_s > self.sensor_timeout_s:
            self.stats.harness_overruns += 1

    def image_stats(self) -> dict[str, int]:
        """The image's own counters (``flexlink_app_stats``, ``app_host.STATS_FIELDS`` then key_provisioned and
        state), empty when the image has none."""
        if not self.runner.has_symbol(self.STATS_SYMBOL):
            return {}
        words = len(STATS_FIELDS)
        values = struct.unpack_from(f"<{words}I2B", self.runner.read_symbol(self.STATS_SYMBOL))
        return dict(zip((*STATS_FIELDS, "key_provisioned", "state"), values))

    def report(self) -> dict[str, object]:
        """The controller process's report: the image's counters (those it does not keep: the bridge's protocol
        checks), the image's last state, the budgets."""
        nvm = self.runner.board.nvm
        image = self.image_stats()
        counters = self._bus_checks.counters.as_dict() | {"sent": self.stats.frames_out}
        counters |= {k: image[k] for k in counters if k in image}
        stats = {k: image[k] for k in ("param_accepted", "param_refused", "mode_accepted", "mode_refused", "refused",
                                       "sensor_auth_failures", "sensor_faults", "resyncs", "sensor_timeouts")
                 if k in image}
        secoc = {k: image[k] for k in ("authenticated", "unauthenticated", "orphaned", "unanswered") if k in image}
        return {
            **stats,
            "image_stats": image,
            "counters": counters | secoc,
            "bridge": {"delivered": self.stats.frames_in, "dropped": self.stats.dropped_in,
                       "rx_overrun": self.runner.board.can.rx_overrun},
            "steps": self.stats.steps,
            "sensor_timeouts": image.get("sensor_timeouts", self.stats.sensor_timeouts),
            "harness_overruns": self.stats.harness_overruns,
            "worst_gap_s": self.stats.worst_gap_s,
            "state": NodeState(self.state).name,
            "fault_code": self.fault_code.name,
            "drive": "flexlink",
            "nvm": {"erases": nvm.erases, "programs": nvm.programs, "refused": nvm.refused},
            "pil": self.budgets.as_dict(self.runner.stack_bytes()),
        }


def build_pil_node(config: ControllerConfig, raw_key: bytes, node_id: int = 0, *, lockstep: bool, sensor_timeout_s: float,
                   weights: Weights | None = None, nvm_file: Path | None = None, hw_crc: bool | None = None,
                   build_root: Path | None = None, profile: str = "block",
                   wall_s: Callable[[], float] = time.monotonic) -> PilNode:
    """The HIL-board image for ``config`` and ``weights`` (built or reused, ``image_runner.build_image``), the
    key ``raw_key`` provisioned and the NVM page of ``nvm_file`` loaded, as a ``PilNode``; ``hw_crc``: the
    CRC-unit build, else the software CRC (None: the CRC unit when the board layer drives one); ``profile``: the runner's cycle counting (``image_runner.PROFILES``);
    ``wall_s``: the host clock [s]."""
    hw_crc = board_has_crc_unit() if hw_crc is None else hw_crc
    files = build_image(config, DBC_PATH, "hil", weights, hw_crc=hw_crc, build_root=build_root)
    runner = ImageRunner(files.elf, files.linker_script, "hil", key=raw_key, nvm_file=nvm_file, hw_crc=True,
                         profile=profile)
    return PilNode(runner, config.period_s, node_id, lockstep=lockstep, sensor_timeout_s=sensor_timeout_s,
                   sizes=runner.sizes(files.map), wall_s=wall_s)
