"""The emulated controller: the harness image (``emu_harness.c``) in a ``CortexM``, with ``FixedController``'s surface.

``CortexMController`` behaves like ``FixedController`` for the golden replay (``step``, the mode
commands, ``weight_crc32``, ``telemetry``, ``master_weights``): ``step`` writes the measurement
into RAM and calls ``flexctl_step`` itself (r0..r2 = ctl, measurement, command), so a profile
holds exactly the instructions of ``flexctl_step`` and its callees, like callgrind's
``--toggle-collect=flexctl_step``. ``profile_golden`` replays a golden record with the profile on.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from pathlib import Path

from firmware_model.c_contract import STATUS_STRUCT, status_from_bytes
from firmware_model.c_golden import GoldenOp, GoldenStep, apply_op, read_golden
from firmware_model.config import ControllerConfig
from firmware_model.cortex_m.crc_unit import CrcUnit
from firmware_model.cortex_m.emulator import CortexM
from firmware_model.cortex_m.image import LINKER_SCRIPT, build_elf
from firmware_model.cortex_m.memory_map import MemoryMap, memory_regions
from firmware_model.cortex_m.profile import Profile
from firmware_model.fixed_controller import COLUMNS
from firmware_model.interface import Command, ControllerState, Measurement

_LAYOUT = struct.Struct("<6I")          # flexctl_emu_layout: offsets and sizes the harness exports


def harness_memory_map(hw_crc: bool) -> MemoryMap:
    """The regions of ``emu.ld``, with the CRC unit when the image drives it."""
    return MemoryMap(memory_regions(LINKER_SCRIPT), [CrcUnit()] if hw_crc else [])


class CortexMController:
    """The cross-compiled controller in the emulator (see module docstring); ``FixedController``-like.

    ``elf``: an image of ``image.build_elf`` for ``config`` and ``cpu`` (None: build or reuse one
    under ``build_root``); ``hw_crc``: the image computes the weight CRC on the CRC unit.
    """

    def __init__(self, config: ControllerConfig, cpu: str = "cortex-m4", elf: str | Path | None = None,
                 build_root: str | Path | None = None, hw_crc: bool = False) -> None:
        self.config = config
        self.cpu = cpu
        self.hw_crc = hw_crc
        if elf is None:
            elf = build_elf(config, cpu, build_root, hw_crc=hw_crc)
        self.machine = CortexM(elf, cpu, harness_memory_map(hw_crc))
        m = self.machine
        (self._crc_offset, self._ctl_size, self._master_offset, status_size, self._w_hidden_offset,
         self._w_output_offset) = _LAYOUT.unpack(m.read(m.address("flexctl_emu_layout"), _LAYOUT.size))
        self._ctl = m.address("flexctl_emu_ctl")
        m.call("flexctl_emu_init")
        if m.i32("flexctl_emu_result") != 0:
            raise RuntimeError(f"flexctl_init failed in the emulator ({m.i32('flexctl_emu_result')})")
        if status_size != STATUS_STRUCT.size:
            raise RuntimeError(f"flexctl_status_t is {status_size} bytes on {cpu}; the emulator expects {STATUS_STRUCT.size}")

    def start_profile(self) -> Profile:
        """Profile every following ``step`` (``flexctl_step`` inclusive) until ``stop_profile``."""
        return self.machine.start_profile()

    def stop_profile(self) -> Profile:
        """End the profile and return it."""
        return self.machine.stop_profile()

    # -- the Controller-like surface ----------------------------------------------------------
    def step(self, measurement: Measurement) -> Command:
        """One ``flexctl_step`` on ``measurement`` (profiled while a profile is on)."""
        m = self.machine
        adc = list(measurement.strain_adc) + [0] * (4 - len(measurement.strain_adc))
        truth = measurement.tip_truth_counts if measurement.tip_truth_counts is not None else 0
        m_addr = m.address("flexctl_emu_measurement")
        c_addr = m.address("flexctl_emu_command")
        m.write(m_addr, struct.pack("<iii4h", measurement.encoder_counts, measurement.setpoint_counts, truth, *adc))
        m.profiled_call("flexctl_step", self._ctl, m_addr, c_addr)
        torque, state = struct.unpack("<hB", m.read(c_addr, 3))
        return Command(torque, ControllerState(state))

    def _op(self, op: int) -> None:
        self.machine.call("flexctl_emu_op", op)

    def arm(self) -> None:
        """INIT -> READY."""
        self._op(GoldenOp.ARM)

    def enable(self) -> None:
        """READY -> RUN (arms READY first when still in INIT); a FAULT stays latched."""
        self._op(GoldenOp.ENABLE)

    def disable(self) -> None:
        """RUN -> READY."""
        self._op(GoldenOp.DISABLE)

    def reset(self) -> None:
        """Clear a FAULT, the estimators and the previous-step memory; back to READY."""
        self._op(GoldenOp.RESET)

    def on_sensor_timeout(self) -> None:
        """Latch FAULT(SENSOR_TIMEOUT)."""
        self._op(GoldenOp.SENSOR_TIMEOUT)

    def set_learning(self, enabled: bool) -> None:
        """Freeze (False) or resume (True) online learning."""
        self._op(GoldenOp.LEARNING_ON if enabled else GoldenOp.LEARNING_OFF)

    def corrupt_weight(self) -> None:
        """Test hook: flip bit 0 of master hidden weight 0."""
        self._op(GoldenOp.CORRUPT)

    def corrupt_snapshot(self) -> None:
        """Test hook: flip bit 0 of the supervisor's snapshot of master hidden weight 0."""
        self._op(GoldenOp.CORRUPT_SNAPSHOT)

    def restore_initial_weights(self) -> None:
        """Load the weights the image was built with (``flexctl_restore_weights``)."""
        self._op(GoldenOp.RESTORE_WEIGHTS)

    def flip_bit(self, byte_offset: int, bit: int) -> None:
        """Flip one bit of ``flexctl_t`` (fault injection: ``byte_offset`` from the struct start)."""
        self.machine.call("flexctl_emu_flip", byte_offset, bit)

    @property
    def weight_crc32(self) -> int:
        """The stored CRC-32 of the weights."""
        return struct.unpack("<I", self.machine.read(self._ctl + self._crc_offset, 4))[0]

    def telemetry(self) -> dict[str, int]:
        """The status integers (``flexctl_get_status``) by ``c_contract.STATUS_FIELDS`` name."""
        m = self.machine
        m.call("flexctl_emu_read")
        return status_from_bytes(m.read(m.address("flexctl_emu_status"), STATUS_STRUCT.size))

    def master_weights(self) -> tuple[list[int], list[int]]:
        """The master weights (Q.M): hidden row-major ``[j * 10 + i]`` and output, biases last."""
        m = self.machine
        m.call("flexctl_emu_read")
        h = self.config.hidden_units
        n = h * COLUMNS
        words = struct.unpack(f"<{n + h + 1}q", m.read(m.address("flexctl_emu_weights"), 8 * (n + h + 1)))
        return list(words[:n]), list(words[n:])

    def weight_image_offsets(self) -> list[tuple[int, int]]:
        """(byte offset in flexctl_t, byte length) of the CRC-protected arrays: forward hidden,
        forward output, master hidden, master output."""
        h = self.config.hidden_units
        w_hidden, w_output, master = self._w_hidden_offset, self._w_output_offset, self._master_offset
        return [(w_hidden, 4 * h * COLUMNS), (w_output, 4 * (h + 1)), (master, 8 * h * COLUMNS),
                (master + 8 * h * COLUMNS, 8 * (h + 1))]


def profile_golden(config: ControllerConfig, cpu: str, data: bytes, build_root: str | Path | None = None,
                   skip: int = 3, hw_crc: bool = False, extra_cflags: Iterable[str] = ()) -> tuple[Profile, CortexMController]:
    """Replay golden ``data`` (``c_golden.golden_bytes``) in the emulator, profiling every step
    after the first ``skip`` (arming and the first, not yet learning, step)."""
    ctl = CortexMController(config, cpu, elf=build_elf(config, cpu, build_root, extra_cflags, hw_crc), hw_crc=hw_crc)
    _, items = read_golden(data)
    k = 0
    for item in items:
        if isinstance(item, GoldenStep):
            if k == skip:
                ctl.start_profile()
            apply_op(ctl, item.op)
            truth = item.tip_truth_counts if config.tip_source == "truth" else None
            cmd = ctl.step(Measurement(item.encoder_counts, item.strain_adc, item.setpoint_counts, truth))
            if (cmd.torque_q15, int(cmd.state), ctl.weight_crc32) != (item.torque_q15, item.state, item.weight_crc32):
                raise RuntimeError(f"{cpu} emulation differs from the golden record at step {k}")
            k += 1
    return ctl.stop_profile(), ctl
